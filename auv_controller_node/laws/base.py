"""The interface every control law implements (ROS-free)."""

from __future__ import annotations

import functools
import threading
from abc import ABC, abstractmethod
from typing import ClassVar, Mapping

import numpy as np

from auv_controller_node.laws.bounded import (ARRAY_OPS, SCALAR_OPS, BoundedStateFeedback, Ops,
                                              fin_limit, simulate_step)
from auv_model.model import Batchable, DivingPlaneModel
from auv_model.params import ParamSpec, ParamValue, defaults
from auv_model.reference import Reference


class LawConfigError(ValueError):
    """Gains or settings a law cannot use; the message says what is valid."""


class ControlLaw(ABC):
    """A stern-plane law d = law(x, reference). make_law checks every value against
    `parameters` (kind, range, length) before construction; construction designs the gains
    from the model and raises LawConfigError for values the design cannot use; `command` is
    then cheap."""

    name: ClassVar[str]
    summary: ClassVar[str]
    parameters: ClassVar[tuple[ParamSpec, ...]] = ()
    # A law that cancels the zero dynamics (every normal-form law of thesis ch. 4) is only
    # valid on a minimum-phase vehicle; the node refuses it elsewhere (the guard).
    cancels_zero_dynamics: ClassVar[bool] = False
    # A law that divides by cos(pitch) (Lg Lf h = B31 cos x2) needs the runtime envelope.
    divides_by_cos_pitch: ClassVar[bool] = False
    # step_refusal flies a step to decide (the chapter-3/4 laws); a law without it refuses none.
    refusal_by_simulation: ClassVar[bool] = False
    # A law whose command depends on its own history (mpc: its fin model and warm start), so
    # that two calls with the same state and reference may differ.
    stateful: ClassVar[bool] = False

    def __init__(self, model: DivingPlaneModel, params: Mapping[str, ParamValue]) -> None:
        self.model = model
        self.params = dict(params)

    @abstractmethod
    def command(self, x: np.ndarray, reference: Reference) -> float:
        """Stern-plane angle (rad) for the (estimated) state x and the depth reference."""

    def describe(self) -> str:
        """One line with the designed gains, for the log."""
        return self.name

    def reset(self, fin: float | None = None) -> None:
        """A stateful law's fin model starts again from `fin` (rad; the supervisor's estimate
        of the applied angle, from the commands it sent); nothing for a stateless law."""

    def solver_fallbacks(self) -> int:
        """How many commands came from the law's own fallback (mpc: a failed or late
        solve); 0 for a law without one."""
        return 0

    def observe_uncertainty(self, covariance: np.ndarray | None) -> None:
        """The error covariance (4 x 4 on [z, theta, w, q]; None: unknown) of the estimate the
        next command is for, as the observer published it; nothing for a law that does not
        use it (mpc can tighten its recoverable band with it)."""

    def recovery_margin(self) -> float | None:
        """The recoverable margin below which the supervisor's recovering fin takes over from
        this law when that is lower than the envelope's (a law that keeps a band of its own:
        mpc); None: the envelope's."""
        return None

    @classmethod
    def step_refusal(cls, model: DivingPlaneModel, step_m: float) -> str | None:
        """Why this law, with its default parameters, cannot be given a setpoint step of
        |step_m| m on `model` (None: it can). With an unlimited fin (the thesis) nothing is
        refused. Otherwise the step is flown once (laws.bounded.simulate_step: eq. 3.2 with
        model.actuator, true state, 100 Hz hold, from rest) and refused when the pitch passes
        90 deg or the depth does not settle in the 2 % band within 120 s; the reason quotes
        what the simulation measured. Cached per (law, model, step to the mm): the first call
        for a step costs up to a few seconds of CPU (`known_step_refusal` says whether a call
        would). Only for laws with refusal_by_simulation (the chapter-3 and chapter-4 laws);
        None for the others. Safe to call from another thread (the controller's worker)."""
        step = _flown_step(cls, model, step_m)
        if step is None:
            return None
        known, refusal = _REFUSALS.get(cls, model, step)
        if known:
            return refusal
        return _REFUSALS.put(cls, model, step, _simulated_refusal(cls, model, step))

    @classmethod
    def known_step_refusal(cls, model: DivingPlaneModel,
                           step_m: float) -> tuple[bool, str | None]:
        """(True, step_refusal(model, step_m)) when that call flies no step (a law without
        refusal_by_simulation, whose step_refusal is cheap; the ideal fin; no step; a step
        already flown), else (False, None): the verdict still costs a simulation."""
        if not cls.refusal_by_simulation:
            return True, cls.step_refusal(model, step_m)
        if getattr(cls.step_refusal, '__func__', None) is not _STEP_REFUSAL:
            return False, None                # its own simulation: never known in advance
        step = _flown_step(cls, model, step_m)
        if step is None:
            return True, None
        return _REFUSALS.get(cls, model, step)

    @classmethod
    def remember_step_refusal(cls, model: DivingPlaneModel, step_m: float,
                              refusal: str | None) -> None:
        """Cache `refusal`, what step_refusal(model, step_m) returned in another process
        (the controller's worker), so that known_step_refusal knows it here too."""
        if getattr(cls.step_refusal, '__func__', None) is not _STEP_REFUSAL:
            return
        step = _flown_step(cls, model, step_m)
        if step is not None:
            _REFUSALS.put(cls, model, step, refusal)


def _flown_step(cls: type[ControlLaw], model: DivingPlaneModel, step_m: float) -> float | None:
    """The step (m, to the mm) step_refusal flies, None when it flies none."""
    step = round(abs(step_m), 3)
    if not cls.refusal_by_simulation or fin_limit(model) is None or step == 0.0:
        return None
    return step


class _RefusalCache:
    """step_refusal's verdicts per (law, model, step to the mm): at most `size`, the oldest
    dropped first; one lock, as the controller's worker thread fills it."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._verdicts: dict[tuple, str | None] = {}
        self._lock = threading.Lock()

    def get(self, cls: type[ControlLaw], model: DivingPlaneModel,
            step: float) -> tuple[bool, str | None]:
        with self._lock:
            key = (cls, model, step)
            return (True, self._verdicts[key]) if key in self._verdicts else (False, None)

    def put(self, cls: type[ControlLaw], model: DivingPlaneModel, step: float,
            refusal: str | None) -> str | None:
        with self._lock:
            self._verdicts[(cls, model, step)] = refusal
            while len(self._verdicts) > self.size:
                del self._verdicts[next(iter(self._verdicts))]
        return refusal


_REFUSALS = _RefusalCache(256)
_STEP_REFUSAL = ControlLaw.step_refusal.__func__


def _simulated_refusal(cls: type[ControlLaw], model: DivingPlaneModel,
                       step: float) -> str | None:
    try:
        law = cls(model, defaults(cls.parameters))
    except ValueError:          # LawConfigError: the law is not buildable here at all
        return None
    try:
        outcome = simulate_step(law.command, model, step)
    except (ArithmeticError, ValueError) as exc:        # e.g. Lg Lf h = 0 at pitch 90 deg
        return (f'{cls.name} with its default parameters does not survive a {step:g} m '
                f'setpoint step with this fin: flown from rest, its command failed ({exc})')
    if outcome.settled:
        return None
    act = model.actuator
    return (f'{cls.name} with its default parameters does not survive a {step:g} m setpoint '
            f'step with this fin (+-{act.angle_limit:.4g} rad, {act.rate_limit:g} rad/s, '
            f'lag {act.time_constant:g} s): flown from rest on the nominal model, '
            f'{outcome.diverged} (peak pitch {np.degrees(outcome.peak_pitch):.1f} deg); use a '
            'feasible reference (reference.type: feasible) or the cascade law')


class LinearStateFeedback(ControlLaw, ABC):
    """d = d_eq - F (x - x_eq(reference)) about the equilibrium at the commanded depth
    (thesis 3.11/3.12 with the regulation error). With a real fin (model.actuator.angle_limit
    finite) the same F in the saturated successive-loop form of laws.bounded, never beyond the
    limit; with the ideal actuator exactly the printed law."""

    gain: np.ndarray
    refusal_by_simulation = True

    @functools.cached_property
    def bounded(self) -> BoundedStateFeedback | None:
        limit = fin_limit(self.model)
        return None if limit is None else BoundedStateFeedback(self.model, self.gain, limit)

    @functools.cached_property
    def _rest(self) -> tuple[float, float]:
        """(w_eq, d_eq) of DivingPlaneModel.equilibrium, the same at every depth."""
        rest, d_eq = self.model.equilibrium(0.0)
        return float(rest[2]), d_eq

    def command(self, x: np.ndarray, reference: Reference) -> float:
        return float(self._law(SCALAR_OPS, np.asarray(x, dtype=float), reference.depth,
                               reference.rate))

    def command_batch(self, x: np.ndarray, depth: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """`command` for each row of x (N, 4) with the reference depth and rate (N,) of that
        row: the same formula on arrays (auv_tools.batch_loop), each row bit for bit the
        value `command` gives it (tests/test_batch_loop.py)."""
        return self._law(ARRAY_OPS, x, depth, rate)

    def _law(self, ops: Ops, x: np.ndarray, depth: Batchable, rate: Batchable) -> Batchable:
        """d = d_eq - F (x - x_eq) (thesis 3.11/3.12) with the ideal fin, else the saturated
        successive loops of BoundedStateFeedback.command_on (laws/bounded.py), on one state
        (SCALAR_OPS, floats) or a batch (ARRAY_OPS, one row of x per run)."""
        w_eq, d_eq = self._rest
        if self.bounded is None:
            return d_eq - ops.dot(self.gain, ops.minus_equilibrium(x, depth, w_eq))
        return self.bounded.command_on(ops, x, depth, rate, w_eq, d_eq)

    def describe(self) -> str:
        a, b = self.model.linearize()
        poles = np.linalg.eigvals(a - b @ self.gain[None, :])
        poles = sorted(np.real_if_close(poles), key=np.real)
        text = (f'{self.name}: F = {np.array2string(self.gain, precision=4)}, '
                f'closed-loop poles {np.array2string(np.array(poles), precision=4)}')
        return text if self.bounded is None else f'{text}; {self.bounded.describe()}'
