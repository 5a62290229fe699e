"""The check every stern-plane command passes before it may reach the fin (ROS-free): the
sim applies it, the observer and `auv_bag reestimate` use it on the commands they hear."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from auv_model.plausibility import COMMAND_BOUND

STERN_PLANE_JOINT = 'stern_plane'


@dataclass(frozen=True)
class CommandCheck:
    """Outcome of checking one stern-plane command message."""

    value: float | None        # the angle to hold, None if rejected
    rejected: str | None       # why it was rejected (a counter key), None if accepted
    saturated: bool = False


def check_command(names: Sequence[str], positions: Sequence[float], limit: float,
                  bound: float = COMMAND_BOUND) -> CommandCheck:
    """Accept a JointState-like command only if it names `stern_plane` once with a finite
    position of at most `bound` rad (auv_model.plausibility: beyond it a command is refused as
    'implausible', not saturated); saturate it to +-limit when a limit is set."""
    names = list(names)
    if names.count(STERN_PLANE_JOINT) != 1:
        return CommandCheck(None, 'wrong_joint_name')
    index = names.index(STERN_PLANE_JOINT)
    if len(positions) != len(names):
        return CommandCheck(None, 'no_position')
    value = float(positions[index])
    if not math.isfinite(value):
        return CommandCheck(None, 'not_finite')
    if abs(value) > bound:
        return CommandCheck(None, 'implausible')
    if limit > 0.0 and abs(value) > limit:
        return CommandCheck(math.copysign(limit, value), None, saturated=True)
    return CommandCheck(value, None)
