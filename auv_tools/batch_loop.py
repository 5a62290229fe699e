"""The lockstep loop of auv_tools.core_loop over a batch of runs at once, ROS-free: the same core
objects (plant, observer, law, supervisor settings) built from the same parameter dicts, their
arithmetic applied to arrays with one entry per run, so that each run gives the values
run_core_loop gives it, bit for bit (tests/test_batch_loop.py; run_core_loop equals the nodes,
tests/test_core_loop_equivalence.py: batch == core_loop == nodes).

One implementation: the batch calls the functions the nodes call, on arrays -
DivingPlaneModel.derivatives (thesis eq. 3.2) under auv_model.integrate.rk4_step with one
coefficient per run (each run's perturbed vehicle), auv_sim_node.plant.fin_step (limit, rate
limit, lag), PlantSimulator.draws (each run's own seeded generators, drawn ahead: the same
values), auv_observer_node.observers.luenberger.zoh_update (thesis 3.21-3.23) and
LinearStateFeedback.command_batch (lqr, pole_placement: thesis 3.11/3.12, the fin-bounded
loops of laws/bounded.py), the supervisor's fin_after (auv_model.actuator.lagged_fin) and
recoverable margin (auv_model.recoverable), the wire's quaternion round trip
(auv_model.frames). numpy's float64 sin and cos give math's values (this suite's machines:
numpy calls libm; tests/test_batch_loop.py checks it); its atan2, exp and arcsin do not (last
bit), so where a value matters those functions use math's, elementwise; where only a decision
does (the recoverable margin against the envelope's thresholds, the
sign of the recovering fin) numpy's, and math's again for the rows near the threshold
(`_screened`). No tolerance anywhere: every run's trace is run_core_loop's, bit for bit.

The supervisor's lockstep path is applied per sample: every input plausible, each estimate
answered at once, the fin estimate and the recoverable margin of ControllerSupervisor
(fin_after, RecoverableRegion.margin on arrays) with the recovering fin and its hysteresis, the
envelope's latched fallback when the fallback is a linear law too (lqr, the default), the
command bounded by the actuator's angle limit. A run that leaves that path - a rejected or
implausible input, estimate or command, a fallback that is not linear - is marked and, after
the batch, run again one at a time by
run_core_loop (its rows replaced: `rerun`, `rerun_reason`); until then it is computed on but
cannot affect another run (every operation is elementwise over runs). A vehicle that leaves
the plausible range is *lost* as the sim's plant is: its state and fin are frozen, it draws
no more input uncertainty, the observer and controller go on with its frozen measurements; it
is marked lost with the time, never dropped.

What a batch needs (`batch_supported`, `BatchError` otherwise): lqr or pole_placement, observer
luenberger (from depth alone or with the imu) with fin_input applied, a setpoint (controller
depth_setpoint) or a constant generated reference (what auv_bag.campaign_spec's `step` sets:
reference.type constant, reference.depth), the same law parameters, observer and rates in every
run; runs may differ in every sim parameter but sensor_rate and integration_step
(parameter_scale.*, parameter_uncertainty_percent, seed, initial_state, noise,
input_uncertainty, actuator) and in the controller's depth_setpoint / reference.depth. Not
vectorised: full_state_smc and cascade (their commands are scalar code in
laws/full_state_smc.py, laws/cascade.py and laws/bounded.py governed_error; batch_supported is
False), mpc (a QP per sample) and the normal-form laws, the other observers (kalman: a Riccati
step per run; hgo_*), fin_input command, the other reference kinds.

Cost (benchmarks/batch_loop_speed.py, benchmarks/README.md): memory 2 x N x S x 4 doubles for
truth and estimate (2500 runs of 30 s: 480 MB; stored sample-major, the trace's arrays are
views), so run large campaigns in chunks; the time goes to the RK4 of eq. 3.2 (libm's cos and
sin, 8 per run per substep), for the runs not lost only (a lost run's state is frozen)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from auv_controller_node.laws.base import LinearStateFeedback
from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_controller_node.supervisor import ControllerSupervisor, fin_after, margin_doubt
from auv_model.frames import carried_covariance, pitch_quaternion, quaternion_pitch
from auv_model.integrate import rk4_step, substeps
from auv_model.model import DivingPlaneModel
from auv_model.params import declared_parameters
from auv_model.profiles import VehicleProfile, load_profile
from auv_model.recoverable import RecoverableRegion
from auv_observer_node.observers.luenberger import LuenbergerObserver, zoh_update
from auv_observer_node.parameters import PARAMETER_GROUPS as OBSERVER_GROUPS
from auv_observer_node.runner import APPLIED
from auv_sim_node.parameters import PARAMETER_GROUPS as SIM_GROUPS
from auv_sim_node.plant import fin_step, state_outside
from auv_sim_node.setup import SimSetup, sim_from_parameters
from auv_tools.core_loop import (ROS_PARAMETERS, CoreLoopError, CoreLoopRun, NodeParameters,
                                 ObserverCore, build_controller, build_observer, run_core_loop)

BATCH_LAWS = ('lqr', 'pole_placement')
BATCH_OBSERVERS = ('luenberger',)
BATCH_REFERENCES = ('setpoint', 'constant')
_SIM_SPECS = declared_parameters(SIM_GROUPS)
# Distance from a threshold within which a screened decision is taken again on math's values
# (_screened): numpy's exp is within 2 ulp of math's, the margin then within ~1e-15.
_SCREEN = 1e-9
# The controller parameters in which the runs of one batch may differ (the step).
PER_RUN_CONTROLLER = frozenset({'depth_setpoint', 'reference.depth'})


class BatchError(ValueError):
    """Runs a batch cannot take (batch_supported False, or runs that differ where a batch
    needs them equal); run them with run_core_loop."""


class RunParameters(NamedTuple):
    """One run: the sim, observer and controller parameter dicts of run_core_loop."""

    sim: Mapping[str, object] = {}
    observer: Mapping[str, object] = {}
    controller: Mapping[str, object] = {}


@dataclass
class BatchTrace:
    """N runs at the S sample instants t_k = k T, k = 0..end_time / T, as run_core_loop's
    traces hold them (truth and estimate as published, CoreLoopRun.truth_sent and
    estimate_sent: before the wire's quaternion round trip of the pitch, which changes it by
    at most an ulp; the controller gets the estimate after it, as the nodes do):

    t          (S,)       s
    truth      (N, S, 4)  [z, theta, w, q] of the plant at t_k (ground_truth)
    estimate   (N, S, 4)  the observer's estimate of sample k (state_estimate)
    fin        (N, S)     rad, the fin angle applied at t_k (stern_plane)
    command    (N, S)     rad, the controller's answer to sample k (stern_plane_cmd)
    reference  (N, S)     m, the depth reference the command was computed for (the
                          generated reference, else the depth setpoint)
    lost       (N,)       bool, the vehicle left the plausible range (the sim's check)
    lost_time  (N,)       s, the first sample instant with the frozen state; nan if not lost
    lost_reason           per run the bound it left (PlantSimulator.lost), None if not lost
    rerun      (N,)       bool, the run left the batch's nominal path and was run by
                          run_core_loop (its rows are that run's)
    rerun_reason          per run why (None if not rerun)"""

    t: np.ndarray
    truth: np.ndarray
    estimate: np.ndarray
    fin: np.ndarray
    command: np.ndarray
    reference: np.ndarray
    lost: np.ndarray
    lost_time: np.ndarray
    lost_reason: list[str | None] = field(default_factory=list)
    rerun: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    rerun_reason: list[str | None] = field(default_factory=list)

    @property
    def runs(self) -> int:
        return self.truth.shape[0]


def batch_supported(controller: str, observer: str, reference: str = 'setpoint',
                    fin_input: str = APPLIED) -> bool:
    """Whether run_batch takes runs of this law, observer, controller reference.type and
    observer fin_input (module docstring)."""
    return (controller in BATCH_LAWS and observer in BATCH_OBSERVERS
            and reference in BATCH_REFERENCES and fin_input == APPLIED)


def trace_from_core_run(run: CoreLoopRun, depth_setpoint: float | None = None) -> BatchTrace:
    """A run_core_loop run as a BatchTrace of N = 1 (the same fields, read the same way).
    `reference` is the published reference (a generated one), else `depth_setpoint` (the
    controller's, which run_core_loop does not record; nan if None); lost_time is the first
    sample from which the truth stays frozen to the end (the lost plant's last state)."""
    stamps, truth = run.truth_sent.arrays()
    t = stamps * 1e-9
    samples = len(stamps)

    def column(trace: Any, width: int) -> np.ndarray:
        values = np.full((samples, width), math.nan)
        index = {int(s): k for k, s in enumerate(stamps)}
        for stamp, value in trace.values.items():
            if stamp in index:
                values[index[stamp]] = value
        return values
    reference = column(run.reference, 1)[:, 0]
    if not run.reference.values:
        reference[:] = math.nan if depth_setpoint is None else depth_setpoint
    lost = run.vehicle_lost is not None
    lost_time = math.nan
    if lost:
        changed = np.flatnonzero(np.any(truth[1:] != truth[:-1], axis=1))
        first = int(changed[-1]) + 2 if changed.size else 1
        lost_time = float(t[min(first, samples - 1)])
    return BatchTrace(t, truth[None], column(run.estimate_sent, 4)[None], column(run.fin, 1).T,
                      column(run.command, 1).T, reference[None], np.array([lost]),
                      np.array([lost_time]), [run.vehicle_lost], np.zeros(1, dtype=bool),
                      [None])


# --- the supervisor's recoverable margin and recovering fin, screened --------------------------

def _screened(region: RecoverableRegion, envelope: Any, x: np.ndarray, depth_setpoint: np.ndarray,
              reference: np.ndarray, fin: np.ndarray, recovering: np.ndarray,
              deviation: float) -> tuple[np.ndarray, np.ndarray]:
    """(recovering, recovering fin) after ControllerSupervisor._check_recovery's hysteresis
    for the margin of x (recoverable region of depth_setpoint, as the supervisor computes it)
    less its margin_doubt (`deviation` of the modal coordinate) and the bang-bang fin of
    RecoverableRegion.recovering_fin (reference depth). Both need only on which side of a
    threshold (the margins of the envelope, 0 for the fin's sign) a value lies: computed with
    numpy's exp (within ~1e-15 of math's), and again with math's for the rows within _SCREEN
    of a threshold, the decisions are those of the exact values."""
    margin = region.margin(x, depth_setpoint, fin, np.exp) - margin_doubt(
        region, deviation, fin, np.exp)
    low, high = envelope.min_recoverable_margin, envelope.release_recoverable_margin
    near = np.flatnonzero((np.abs(margin - low) < _SCREEN) | (np.abs(margin - high) < _SCREEN))
    if near.size:
        margin[near] = region.margin(x[near], depth_setpoint[near], fin[near]) - margin_doubt(
            region, deviation, fin[near])
    recovering = np.where(recovering, margin <= high, margin < low)
    if not np.any(recovering):
        return recovering, np.zeros_like(fin)
    xi = region.coordinate(x, reference, fin, np.exp)
    near = np.flatnonzero(np.abs(xi) < _SCREEN)
    if near.size:
        xi[near] = region.coordinate(x[near], reference[near], fin[near])
    return recovering, region.push_back(xi)


def _wire(state: np.ndarray) -> np.ndarray:
    """core_loop.wire_state per row: the pitch after the quaternion round trip."""
    out = state.copy()
    out[:, 1] = quaternion_pitch(*pitch_quaternion(state[:, 1]))
    return out


# --- building ---------------------------------------------------------------------------------

def _given(run: RunParameters, end_time: float) -> tuple[dict, dict, dict]:
    """The three dicts as run_core_loop completes them."""
    observer, controller = dict(run.observer), dict(run.controller)
    observer.setdefault('observer', 'luenberger')
    controller.setdefault('controller', 'lqr')
    return {'lockstep': True, 'end_time': end_time, **run.sim}, observer, controller


def _build(node: str, groups: Any, given: Mapping[str, object], build: Any) -> Any:
    try:
        return build(NodeParameters(node, groups, given))
    except CoreLoopError as exc:
        exc.node = exc.node or node
        raise


def _key(values: Mapping[str, object]) -> tuple:
    return tuple(sorted((k, repr(v)) for k, v in values.items()))


def _sim(given: Mapping[str, object], profiles: dict[str, VehicleProfile]) -> SimSetup:
    """The sim's core objects as core_loop.build_sim builds them (each value checked by its
    ParamSpec, CoreLoopError naming auv_sim otherwise), the nominal profile loaded once."""
    values: dict[str, object] = {}
    for name, value in given.items():
        if name in ROS_PARAMETERS:
            continue
        if name not in _SIM_SPECS:
            raise CoreLoopError(f'auv_sim has no parameter {name!r}')
        try:
            values[name] = _SIM_SPECS[name].validate(value, name)
        except ValueError as exc:
            raise CoreLoopError(str(exc)) from exc
    name = str(values.get('vehicle_profile', _SIM_SPECS['vehicle_profile'].default))
    try:
        if name not in profiles:
            profiles[name] = load_profile(name)
        return sim_from_parameters(values, nominal=profiles[name])
    except ValueError as exc:              # ProfileError is one
        error = CoreLoopError(str(exc))
        error.node = 'auv_sim'
        raise error from exc


@dataclass
class _Setup:
    sims: list[SimSetup]
    observer: ObserverCore
    supervisors: list[ControllerSupervisor]


def _setup(end_time: float, runs: Sequence[RunParameters]) -> _Setup:
    """Every run's plant; the observer and the supervisor built once per distinct dict (runs
    share the law and observer, module docstring)."""
    sims: list[SimSetup] = []
    profiles: dict[str, VehicleProfile] = {}
    supervisors: list[ControllerSupervisor] = []
    built: dict[tuple, ControllerSupervisor] = {}
    first_observer: dict | None = None
    first_law: dict | None = None
    observer: ObserverCore | None = None
    for run in runs:
        sim, observer_given, controller_given = _given(run, end_time)
        if first_observer is None:
            first_observer = observer_given
            observer = _build('auv_observer', OBSERVER_GROUPS, observer_given, build_observer)
        elif _key(observer_given) != _key(first_observer):
            raise BatchError('the runs of a batch share the observer parameters')
        law = {k: v for k, v in controller_given.items() if k not in PER_RUN_CONTROLLER}
        if first_law is None:
            first_law = law
        elif _key(law) != _key(first_law):
            raise BatchError('the runs of a batch differ in the controller only in '
                             f'{sorted(PER_RUN_CONTROLLER)}')
        key = _key(controller_given)
        if key not in built:
            built[key] = _build('auv_controller', CONTROLLER_GROUPS, controller_given,
                                build_controller)
        supervisors.append(built[key])
        sims.append(_sim(sim, profiles))
    if observer is None:
        raise BatchError('a batch needs at least one run')
    return _Setup(sims, observer, supervisors)


def _check(setup: _Setup) -> None:
    runner, supervisor = setup.observer.runner, setup.supervisors[0]
    law = supervisor.law
    kind = supervisor.reference_spec.kind
    if not (batch_supported(law.name, runner.observer.name, kind, runner.fin_input)
            and isinstance(law, LinearStateFeedback)
            and isinstance(runner.observer, LuenbergerObserver)):
        raise BatchError(f'not vectorised: controller {law.name}, observer '
                         f'{runner.observer.name}, reference {kind}, fin_input '
                         f'{runner.fin_input} (batch_supported)')
    periods = {(s.period_ns, s.plant.config.integration_step) for s in setup.sims}
    if len(periods) != 1:
        raise BatchError('the runs of a batch share sensor_rate and integration_step')
    if runner.observer.sample_period != setup.sims[0].period \
            or supervisor.period_ns != setup.sims[0].period_ns:
        raise BatchError('the batch needs the observer and controller at the sensor rate')


# --- the run ----------------------------------------------------------------------------------

def run_batch(end_time: float, runs: Sequence[RunParameters]) -> BatchTrace:
    """The lockstep loop of every run until t = end_time (s), each as run_core_loop(end_time,
    run.sim, run.observer, run.controller) computes it (module docstring); BatchError for runs
    a batch cannot take, CoreLoopError for parameters a node would refuse."""
    if not end_time > 0.0:
        raise CoreLoopError('the core loop needs an end_time > 0')
    runs = [r if isinstance(r, RunParameters) else RunParameters(*r) for r in runs]
    setup = _setup(end_time, runs)
    _check(setup)
    trace, reasons = _Batch(setup).run()
    for n in [n for n, reason in enumerate(reasons) if reason is not None]:
        sim, observer, controller = _given(runs[n], end_time)
        single = trace_from_core_run(run_core_loop(end_time, sim, observer, controller),
                                     float(setup.supervisors[n].depth_reference))
        for name in ('truth', 'estimate', 'fin', 'command', 'reference', 'lost',
                     'lost_time'):
            getattr(trace, name)[n] = getattr(single, name)[0]
        trace.lost_reason[n] = single.lost_reason[0]
        trace.rerun[n] = True
        trace.rerun_reason[n] = reasons[n]
    return trace


class _Batch:
    """The per-sample loop of core_loop._LockstepLoop on arrays (module docstring)."""

    def __init__(self, setup: _Setup) -> None:
        sims, runner, supervisor = setup.sims, setup.observer.runner, setup.supervisors[0]
        self.setup = setup
        n = len(sims)
        self.period, self.period_ns = sims[0].period, sims[0].period_ns
        self.samples = sims[0].end_step + 1
        self.steps, self.h = substeps(self.period, sims[0].plant.config.integration_step)
        plants = [s.plant for s in sims]
        cfgs = [p.config for p in plants]

        def per_run(values: Sequence[float]) -> np.ndarray:
            return np.array(values, dtype=float)
        # The plant (PlantSimulator.advance / measure), one entry per run.
        self.model = DivingPlaneModel(*(per_run([getattr(p.model, name) for p in plants])
                                        for name in ('u', 'A31', 'A32', 'B31', 'A41', 'A42',
                                                     'B41')))
        self.state = per_run([p.state for p in plants])
        self.fin = per_run([p.fin_angle for p in plants])
        self.sim_limit = per_run([c.stern_plane_limit for c in cfgs])
        self.command_bound = per_run([p.bounds.command for p in plants])
        self.target_bound = np.where(self.sim_limit > 0.0, self.sim_limit, self.command_bound)
        h = self.h
        self.decay = per_run([math.exp(-h / c.fin_time_constant) if c.fin_time_constant > 0.0
                              else 0.0 for c in cfgs])
        self.max_change = per_run([c.fin_rate_limit * h if c.fin_rate_limit > 0.0 else math.inf
                                   for c in cfgs])
        self.bounds = per_run([[p.bounds.depth, p.bounds.pitch, p.bounds.heave_velocity,
                                p.bounds.pitch_rate] for p in plants])
        self.noise_std = per_run([[c.depth_noise_std, c.pitch_noise_std,
                                   c.pitch_rate_noise_std] for c in cfgs])
        # Each plant's draws ahead, one run at a time into the batch's arrays (no copy of all).
        self.noisy = np.zeros(n, dtype=bool)
        self.noise = np.zeros((self.samples, n, 3))
        self.disturbance = np.zeros((self.samples - 1, n))
        for index, plant in enumerate(plants):
            noise, disturbance = plant.draws(self.samples)
            if noise is not None:
                self.noisy[index] = True
                self.noise[:, index] = noise
            if disturbance is not None:
                self.disturbance[:, index] = disturbance
        # The runs still integrated (not lost) and their vehicles (_advance).
        self.active = np.arange(n)
        self.active_model = self.model
        self.lost = np.zeros(n, dtype=bool)
        self.lost_time = np.full(n, math.nan)
        self.lost_reason: list[str | None] = [None] * n
        # The observer (EstimatorRunner, lockstep, fin_input applied).
        self.runner = runner
        self.phi, self.gamma = runner.observer.discretization(self.period)
        self.uses_imu = runner.observer.uses_imu        # luenberger.use_imu
        # The controller (ControllerSupervisor's nominal lockstep path).
        self.supervisor = supervisor
        self.law: LinearStateFeedback = supervisor.law
        self.depth_setpoint = per_run([s.depth_reference for s in setup.supervisors])
        spec = supervisor.reference_spec
        self.generated = spec.kind != 'setpoint'
        self.reference = (per_run([s.reference_spec.depth for s in setup.supervisors])
                          if self.generated else self.depth_setpoint)
        region = supervisor.region
        self.region = None if region is None or region.infinite else region
        self.reasons: list[str | None] = [None] * n

    def _leave(self, mask: np.ndarray, k: int, why: str) -> None:
        """Runs in `mask` leave the nominal path at sample k (re-run by run_core_loop)."""
        if not mask.any():
            return
        for n in np.flatnonzero(mask):
            if self.reasons[n] is None:
                self.reasons[n] = f'{why} at t = {k * self.period:.2f} s'

    def run(self) -> tuple[BatchTrace, list[str | None]]:
        n, samples = len(self.state), self.samples
        # Sample-major storage (each sample's rows contiguous); the trace holds (N, S) views.
        truth, estimates = np.empty((samples, n, 4)), np.empty((samples, n, 4))
        fins, commands, references = (np.empty((samples, n)) for _ in range(3))
        trace = BatchTrace(
            t=np.arange(samples) * self.period_ns * 1e-9, truth=truth.swapaxes(0, 1),
            estimate=estimates.swapaxes(0, 1), fin=fins.T, command=commands.T,
            reference=references.T, lost=self.lost, lost_time=self.lost_time,
            lost_reason=self.lost_reason, rerun=np.zeros(n, dtype=bool),
            rerun_reason=[None] * n)
        runner, supervisor = self.runner, self.supervisor
        observer_bounds = np.array([runner.bounds.depth, runner.bounds.pitch,
                                    runner.bounds.heave_velocity, runner.bounds.pitch_rate])
        plausible = supervisor.plausible
        controller_bounds = np.array([plausible.depth, plausible.pitch,
                                      plausible.heave_velocity, plausible.pitch_rate])
        envelope = supervisor.envelope
        checks_envelope = not (self.law is supervisor.fallback
                               or self.law.name == supervisor.fallback.name)
        # The envelope's latched fallback (_check_envelope): on arrays when it is a linear
        # law too (lqr, the default), else the run is re-run.
        fallback = supervisor.fallback
        batch_fallback = isinstance(fallback, LinearStateFeedback)
        fallen = np.zeros(n, dtype=bool)
        limit = supervisor.actuator.angle_limit
        zero = np.zeros(n)
        estimate = held = fin_estimate = zero
        recovering = np.zeros(n, dtype=bool)
        # envelope.recoverable_sigmas standard deviations of the modal coordinate under the
        # covariance luenberger publishes with every estimate (constant), as the wire carries it
        deviation = 0.0 if self.region is None else envelope.deviation(
            self.region, carried_covariance(runner.observer.covariance()))
        with np.errstate(over='ignore', invalid='ignore', under='ignore', divide='ignore'):
            for k in range(samples):
                # The sim publishes sample k: measurement (its noise), truth, applied fin.
                state = self.state
                noise = self.noise[k]
                std = self.noise_std
                depth = np.where(self.noisy, state[:, 0] + std[:, 0] * noise[:, 0], state[:, 0])
                rate = np.where(self.noisy, state[:, 3] + std[:, 2] * noise[:, 2], state[:, 3])
                pitch = np.where(self.noisy, state[:, 1] + std[:, 1] * noise[:, 1], state[:, 1])
                truth[k] = state
                fins[k] = self.fin
                # The observer: the readings' plausibility (imu pitch: the wire's, |.| <= pi
                # when finite), then reset (k = 0) or update with the applied fin.
                self._leave(~(np.abs(depth) <= observer_bounds[0]), k, 'depth rejected')
                self._leave(~(np.isfinite(pitch) & (np.abs(rate) <= observer_bounds[3])), k,
                            'imu rejected')
                # The imu pitch the observer decodes (the message's quaternion round trip).
                imu_pitch = quaternion_pitch(*pitch_quaternion(pitch)) if self.uses_imu \
                    else None
                if k == 0:
                    start = runner.initial_estimate
                    estimate = np.zeros((n, 4))
                    if start is None:
                        estimate[:, 0] = depth
                        if self.uses_imu:
                            estimate[:, 1], estimate[:, 3] = imu_pitch, rate
                    else:
                        estimate[:] = np.asarray(start, dtype=float)
                elif self.uses_imu:
                    estimate = zoh_update(self.phi, self.gamma, estimate, self.fin, depth,
                                          imu_pitch, rate)
                else:
                    estimate = zoh_update(self.phi, self.gamma, estimate, self.fin, depth)
                self._leave(~np.all(np.abs(estimate) <= observer_bounds, axis=1), k,
                            'estimate implausible')
                estimates[k] = estimate
                received = _wire(estimate)
                # The controller (ControllerSupervisor.on_state, event-driven, fresh).
                self._leave(~np.all(np.abs(received) <= controller_bounds, axis=1), k,
                            'state rejected')
                if self.region is not None and k > 0:
                    fin_estimate = fin_after(fin_estimate, held, supervisor.actuator,
                                             self.period)
                if checks_envelope:
                    # Envelope.violation of a linear law: |pitch| beyond max_pitch
                    leaving = ~fallen & (np.abs(received[:, 1]) > envelope.max_pitch)
                    if batch_fallback:
                        fallen = fallen | leaving
                    else:
                        self._leave(leaving, k, 'envelope fallback')
                command = self.law.command_batch(received, self.reference, zero)
                if np.any(fallen):
                    command = np.where(fallen, fallback.command_batch(
                        received, self.reference, zero), command)
                if self.region is not None and envelope.min_recoverable_margin > 0.0:
                    # _check_recovery's hysteresis, then the recovering fin instead of the law
                    recovering, fin_command = _screened(
                        self.region, envelope, received, self.depth_setpoint, self.reference,
                        fin_estimate, recovering, deviation)
                    command = np.where(recovering, fin_command, command)
                self._leave(~(np.abs(command) <= plausible.command), k, 'command bounded')
                command = np.where(np.abs(command) <= limit, command,
                                   np.copysign(limit, command))
                held = command
                commands[k] = command
                references[k] = self.reference
                if k == samples - 1:
                    break
                # The sim checks the command (check_command) and integrates one period.
                self._leave(~(np.abs(command) <= self.command_bound), k, 'command refused')
                applied = np.where((self.sim_limit > 0.0) & (np.abs(command) > self.sim_limit),
                                   np.copysign(self.sim_limit, command), command)
                self._advance(applied, k)
        return trace, self.reasons

    def _advance(self, command: np.ndarray, k: int) -> None:
        """PlantSimulator.advance for every run not lost (only those are integrated: the
        others keep their state and fin); a run leaving the plausible range keeps its last
        state and fin (lost at t_(k+1))."""
        active = self.active
        if active.size == 0:
            return
        every = active.size == self.state.shape[0]

        def mine(values: np.ndarray) -> np.ndarray:
            return values if every else values[active]
        target = mine(command) + mine(self.disturbance[k])
        bound = mine(self.target_bound)
        target = np.maximum(-bound, np.minimum(bound, target))
        x = tuple(mine(self.state).T)
        fin = mine(self.fin)
        decay, max_change = mine(self.decay), mine(self.max_change)
        rhs = self.active_model.derivatives
        for _ in range(self.steps):
            fin = fin_step(fin, target, decay, max_change)
            x = rk4_step(rhs, x, fin, self.h)
        new = np.stack(x, axis=1)
        inside = np.all(np.abs(new) <= mine(self.bounds), axis=1)     # a NaN is outside too
        kept = active[inside]
        self.state[kept] = new[inside]
        self.fin[kept] = fin[inside]
        if inside.all():
            return
        for n, row in zip(active[~inside], new[~inside]):
            bounds = self.setup.sims[n].plant.bounds
            self.lost_reason[n] = state_outside(bounds, row) or 'integration failed'
            self.lost_time[n] = (k + 1) * self.period_ns * 1e-9
            self.lost[n] = True
        self.active = kept
        model = self.model
        self.active_model = DivingPlaneModel(*(getattr(model, name)[kept] for name in (
            'u', 'A31', 'A32', 'B31', 'A41', 'A42', 'B41')))
