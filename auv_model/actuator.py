"""The stern-plane actuator of a vehicle (issue 10): angle limit, rate limit and first-order
lag. The sim applies them in this order: the command is clipped to the angle limit, and the fin
follows it as a first-order lag whose rate is limited. `IDEAL_ACTUATOR` (no limit, no lag) is
the thesis's assumption.

Layer 1: imports nothing of the suite."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ActuatorSpec:
    """What the fin can do: |delta| <= angle_limit (rad), |delta'| <= rate_limit (rad/s), and
    delta' = (delta_c - delta) / time_constant (s) within the rate limit; inf (limits) and 0
    (time constant) mean none."""

    angle_limit: float = math.inf
    rate_limit: float = math.inf
    time_constant: float = 0.0

    @property
    def ideal(self) -> bool:
        """No limit and no lag: the fin is where it is commanded (the thesis)."""
        return (math.isinf(self.angle_limit) and math.isinf(self.rate_limit)
                and self.time_constant == 0.0)


IDEAL_ACTUATOR = ActuatorSpec()
