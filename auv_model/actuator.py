"""The stern-plane actuator of a vehicle (issue 10): angle limit, rate limit and first-order
lag. The sim applies them in this order: the command is clipped to the angle limit, and the fin
follows it as a first-order lag whose rate is limited. `IDEAL_ACTUATOR` (no limit, no lag) is
the thesis's assumption.

`lagged_fin` takes a float (the nodes) or an array with one entry per run of a batch
(auv_tools.batch_loop): one formula, branch-free through `where`, the same bits either way;
`where`, `clip` and `exact_exp` are the float/array operations it and auv_model.recoverable use.

Layer 1: imports nothing of the suite."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# A float, or an array of one value per run of a batch (auv_tools.batch_loop).
Batchable = float | np.ndarray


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


def where(condition: Batchable, then: Batchable, otherwise: Batchable) -> Batchable:
    """np.where on arrays (a batch), the conditional expression on floats (both sides are
    evaluated either way)."""
    if isinstance(condition, np.ndarray):
        return np.where(condition, then, otherwise)
    return then if condition else otherwise


def clip(value: Batchable, limit: float) -> Batchable:
    """min(limit, max(-limit, value)), elementwise on arrays."""
    if isinstance(value, np.ndarray):
        return np.minimum(limit, np.maximum(-limit, value))
    return min(limit, max(-limit, value))


def exact_exp(value: Batchable) -> Batchable:
    """math.exp, elementwise on arrays (numpy's exp differs from math's in the last bit on this
    suite's machines); the entries equal to the first computed once (in lagged_fin most entries
    of a batch share one value)."""
    if not isinstance(value, np.ndarray):
        return math.exp(value)
    flat = value.ravel()
    if flat.size == 0:
        return np.empty_like(value)
    result = np.full(flat.size, math.exp(flat[0]))
    other = np.flatnonzero(flat != flat[0])
    result[other] = np.fromiter(map(math.exp, flat[other].tolist()), float, other.size)
    return result.reshape(value.shape)


def lagged_fin(fin: Batchable, target: Batchable, dt: float, time_constant: float,
               rate_limit: float) -> Batchable:
    """The fin angle `dt` s after `fin` with the (clipped) `target` held: the sim's
    rate-limited first-order lag in continuous time, delta' = sat_r((target - delta) / tau):
    at the rate limit while farther than rate_limit * time_constant from the target, then
    exponential (the travel of auv_model.recoverable's cost). rate_limit inf: no rate limit;
    time_constant 0: no lag. `fin` and `target` floats or arrays (elementwise, module
    docstring)."""
    if dt <= 0.0:
        return fin
    error = target - fin
    sign = where(error > 0.0, 1.0, -1.0)
    slow = abs(error) - rate_limit * time_constant    # the distance covered at the rate limit
    ramp = slow > 0.0
    at_rate = ramp & (dt * rate_limit <= slow)        # still at the rate limit after dt
    if time_constant == 0.0:
        settled = target
    else:
        late = ramp & (dt * rate_limit > slow)        # the lag's last dt - slow / rate_limit
        rest = where(late, dt - slow / rate_limit, dt)
        tail = where(late, sign * rate_limit * time_constant, error)
        settled = target - tail * exact_exp(-rest / time_constant)
    return where(error == 0.0, fin, where(at_rate, fin + sign * rate_limit * dt, settled))
