"""The lockstep loop without ROS: the ROS-free cores of the three nodes in one process, called
in the order and with the stamps the lockstep nodes use, so that a run gives the same truth,
estimate, command and applied fin as `auv_tools.inprocess.run_full_loop` bit for bit
(tests/test_core_loop_equivalence.py), in a fraction of the wall time (benchmarks/README.md).

What runs (the nodes' own objects, built by the nodes' own factories from the same parameter
dicts and defaults: auv_sim_node.setup, auv_observer_node.setup, auv_controller_node.setup):
- sim: auv_sim_node.plant.PlantSimulator (thesis eq. 3.2, RK4) under the lockstep protocol of
  auv_sim_node.lockstep (LockstepScheduler, CommandStamps) and the fin check
  auv_model.command.check_command, as auv_sim_node.node.SimNode builds and calls them;
- observer: auv_observer_node.runner.EstimatorRunner with the observer from the registry, fed
  on_depth / on_imu and its fin input (`deliver_fin_input`) as auv_observer_node.node does;
- controller: auv_controller_node.supervisor.ControllerSupervisor with the law of
  auv_controller_node.laws.make_law, fed on_state, as auv_controller_node.node does.
Observer `none` is state feedback: the controller gets ground_truth (run_full_loop's remap).

Lockstep, per sample k (t_k = k T): the sim measures the plant (noise drawn once per sample)
and publishes depth, imu, ground_truth and the applied fin stamped t_k; the observer
estimates sample k; the controller answers the estimate with the command stamped t_k; the sim
applies it (saturated to its fin limit) and integrates one period. The sample ends the run at
end_time; its estimate and command are still recorded, as the monitor receives them. Every
receiver's clock reads t_k (the sim's /clock); it matters only to the stamp checks, which a
lockstep run never trips. A sample the controller does not answer counts a lockstep miss and
the sim holds its last command, as its lockstep_timeout does.

What crosses a topic is what a subscriber decodes: pitch goes through the quaternion of the
messages (auv_ros.messages), so `wire_pitch` reproduces that round trip ROS-free; every other
value is a float64 field.

Not reproduced (wall-time or ROS-graph matters of a lockstep run, none of which changes what
is computed): lockstep_timeout, lockstep_min_subscribers, lockstep_start_delay, command_source
and the real-time watchdog, the process parameters (cpu_affinity, realtime_priority: a core
run never changes its process's scheduling), /diagnostics, logs, run-time parameter changes.
The nodes also build every law and observer at start-up to check its parameters (check_all);
here only the values of the others are checked (ParamSpec.validate), the selected ones are
built. A
parameter name the node does not declare is refused here (CoreLoopError), where an in-process
node ignores it.

ROS-free (tests/test_layers.py keeps it so): numpy and the suite's core modules only, although
it lives in auv_tools (layer 4)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_controller_node.setup import controller_from_parameters
from auv_controller_node.supervisor import ControllerSupervisor, Decision
from auv_model.command import STERN_PLANE_JOINT, check_command
from auv_model.frames import carried_covariance, pitch_quaternion, quaternion_pitch
from auv_model.params import ParamGroups, ParamSpec, ParamValue, declared_parameters
from auv_observer_node.observers import NO_OBSERVER
from auv_observer_node.parameters import PARAMETER_GROUPS as OBSERVER_GROUPS
from auv_observer_node.runner import APPLIED, EstimatorRunner, InputOutcome
from auv_observer_node.setup import observer_from_parameters
from auv_sim_node.lockstep import Answer, CommandStamps, LockstepScheduler
from auv_sim_node.parameters import PARAMETER_GROUPS as SIM_GROUPS
from auv_sim_node.plant import PlantSimulator
from auv_sim_node.setup import sim_from_parameters

# Parameters ROS itself declares on every node (lockstep.yaml sets use_sim_time): accepted and
# not used, the core loop is always lockstep on sim time.
ROS_PARAMETERS = frozenset({'use_sim_time'})
COMMAND_NAMES = (STERN_PLANE_JOINT,)     # the joint of stern_plane_cmd and stern_plane


class CoreLoopError(ValueError):
    """Parameters the core loop cannot run with (the nodes would refuse them at start-up);
    `node` names the node that refuses them (auv_sim, auv_observer or auv_controller)."""

    node: str | None = None


# --- the wire ---------------------------------------------------------------------------------

def wire_pitch(pitch: float) -> float:
    """The pitch a subscriber reads after the quaternion round trip of a message."""
    return quaternion_pitch(*pitch_quaternion(float(pitch)))


def wire_state(state: Sequence[float]) -> tuple[float, float, float, float]:
    """[z, theta, w, q] as a subscriber of an Odometry reads it (auv_ros.messages
    fill_odometry then odometry_to_state)."""
    return (float(state[0]), wire_pitch(state[1]), float(state[2]), float(state[3]))


# --- parameters -------------------------------------------------------------------------------

class NodeParameters:
    """A node's declared parameters (its PARAMETER_GROUPS) at their defaults with `given` on
    top, each checked by its ParamSpec as the node's ParameterSet declares it; CoreLoopError
    for a value the spec refuses or a name the node does not declare."""

    def __init__(self, node: str, groups: ParamGroups, given: Mapping[str, object]) -> None:
        self.node = node
        self.specs: dict[str, ParamSpec] = declared_parameters(groups)
        self._values: dict[str, ParamValue] = {
            name: spec.default for name, spec in self.specs.items()}
        for name, value in given.items():
            if name in ROS_PARAMETERS:
                continue
            if name not in self.specs:
                raise CoreLoopError(f'{node} has no parameter {name!r}')
            try:
                self._values[name] = self.specs[name].validate(value, name)
            except ValueError as exc:
                raise CoreLoopError(str(exc)) from exc

    def value(self, name: str) -> ParamValue:
        value = self._values[name]
        return list(value) if isinstance(value, list) else value

    def values(self, prefix: str) -> dict[str, ParamValue]:
        """{short name: value} of every parameter under `prefix` (ParameterSet.values)."""
        return {name[len(prefix):]: self.value(name) for name in self.specs
                if name.startswith(prefix)}


# --- the three cores, built as the nodes build them -------------------------------------------

@dataclass
class SimCore:
    """auv_sim_node.node.SimNode's ROS-free state in lockstep."""

    plant: PlantSimulator
    schedule: LockstepScheduler
    command_stamps: CommandStamps
    period_ns: int
    period: float
    command: float = 0.0                  # last valid command, held (zero-order hold)
    rejected: dict[str, int] = field(default_factory=dict)
    saturated: int = 0

    def on_command(self, stamp_ns: int, names: Sequence[str],
                   positions: Sequence[float]) -> bool:
        """SimNode._on_command in lockstep: a command stamped `stamp_ns`; True when it answers
        the current sample (then the plant has advanced one period)."""
        now_ns = self.schedule.sample_time_ns()
        refusal = self.command_stamps.refusal(stamp_ns, now_ns)
        if refusal is not None:
            self._reject(refusal)
            return False
        if self.schedule.on_command(stamp_ns, 0.0) is Answer.IGNORE:
            return False
        check = check_command(names, positions, self.plant.config.stern_plane_limit,
                              self.plant.bounds.command)
        if check.rejected is not None:
            self._reject(check.rejected)
        else:
            self.saturated += int(check.saturated)
            self.command = check.value
            self.command_stamps.on_applied(stamp_ns)
        self.advance()
        return True

    def advance(self) -> None:
        """SimNode._lockstep_advance without the publishing: one period with the held
        command (the lockstep watchdog never fires)."""
        self.plant.advance(self.period, self.command)
        self.schedule.advance()

    def _reject(self, key: str) -> None:
        self.rejected[key] = self.rejected.get(key, 0) + 1


def build_sim(params: NodeParameters) -> SimCore:
    """The plant and the lockstep schedule as SimNode builds them (auv_sim_node.setup
    sim_from_parameters: the profile scaled by the perturbation factors, the fin from
    `actuator`)."""
    if not params.value('lockstep'):
        raise CoreLoopError('the core loop is lockstep only (lockstep = false given)')
    if params.value('end_time') <= 0:
        raise CoreLoopError('the core loop needs an end_time > 0')
    try:
        setup = sim_from_parameters(params.values(''))
    except ValueError as exc:              # ProfileError is one
        raise CoreLoopError(str(exc)) from exc
    return SimCore(setup.plant, setup.schedule, setup.command_stamps, setup.period_ns,
                   setup.period)


@dataclass
class ObserverCore:
    """auv_observer_node.node.ObserverNode's ROS-free state in lockstep (trigger input)."""

    runner: EstimatorRunner

    @property
    def fin_topic(self) -> str:
        """The topic of the observer's fin input (ObserverNode subscribes this one only):
        `stern_plane`, the sim's applied angle, for fin_input applied; `stern_plane_cmd`, the
        controller's command, for fin_input command."""
        return 'stern_plane' if self.runner.fin_input == APPLIED else 'stern_plane_cmd'


def build_observer(params: NodeParameters) -> ObserverCore | None:
    """The EstimatorRunner as ObserverNode builds it (auv_observer_node.setup
    observer_from_parameters; None for observer `none`)."""
    if params.value('observer') == NO_OBSERVER:
        return None
    try:
        setup = observer_from_parameters(params.values(''), lockstep=True)
    except ValueError as exc:              # ObserverConfigError, ProfileError
        raise CoreLoopError(str(exc)) from exc
    return ObserverCore(setup.runner)


def build_controller(params: NodeParameters) -> ControllerSupervisor:
    """The supervisor, law and fallback as ControllerNode builds them, lockstep
    (auv_controller_node.setup controller_from_parameters)."""
    try:
        return controller_from_parameters(params.values(''), lockstep=True).supervisor
    except ValueError as exc:              # LawConfigError, ProfileError
        raise CoreLoopError(str(exc)) from exc


# --- the observer's fin input -----------------------------------------------------------------

def deliver_fin_input(observer: ObserverCore, topic: str, stamp_ns: int, angle: float,
                      now_ns: int) -> InputOutcome | None:
    """What the observer node does with a fin message on `topic` (`stern_plane`: the sim's
    applied angle stamped t_k, EstimatorRunner.on_fin; `stern_plane_cmd`: the controller's
    command, EstimatorRunner.on_command): it handles the one its fin_input subscribes
    (ObserverCore.fin_topic), in lockstep; None for the other (not subscribed)."""
    if topic != observer.fin_topic:
        return None
    handle = observer.runner.on_fin if topic == 'stern_plane' else observer.runner.on_command
    return handle(stamp_ns, COMMAND_NAMES, (angle,), now_ns, True, True)


# --- the run ----------------------------------------------------------------------------------

@dataclass
class Trace:
    """One topic as LoopMonitor's Series: values by stamp (ns), the first of a repeated
    stamp kept; `arrays()` gives (stamps int64, values float, one row per stamp)."""

    values: dict[int, tuple] = field(default_factory=dict)

    def add(self, stamp_ns: int, value: Iterable[float]) -> None:
        self.values.setdefault(stamp_ns, tuple(value))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        stamps = sorted(self.values)
        return (np.array(stamps, dtype=np.int64),
                np.array([self.values[s] for s in stamps], dtype=float))


@dataclass
class CoreLoopRun:
    """What a core-loop run produced, in LoopMonitor's layout (truth, estimate, fin, command;
    `.arrays()` on each), with the sim's lockstep misses and rejected commands and the
    generated reference (depth_setpoint, when the controller generates one)."""

    truth: Trace = field(default_factory=Trace)
    estimate: Trace = field(default_factory=Trace)
    fin: Trace = field(default_factory=Trace)
    command: Trace = field(default_factory=Trace)
    reference: Trace = field(default_factory=Trace)
    depth: Trace = field(default_factory=Trace)      # the depth sensor's reading (m)
    # the imu's (pitch, pitch rate) readings and their variances, as fill_pitch_imu takes them
    imu: Trace = field(default_factory=Trace)
    # ground_truth and state_estimate as their publishers fill them (before the quaternion
    # round trip of the wire that truth and estimate have been through)
    truth_sent: Trace = field(default_factory=Trace)
    estimate_sent: Trace = field(default_factory=Trace)
    # the observer's error covariance with each estimate (EstimatorRunner.covariance_at)
    covariance: dict[int, np.ndarray | None] = field(default_factory=dict)
    # each node's final /diagnostics status: {node: (level, message, values)}, ROS-free
    diagnostics: dict[str, tuple[int, str, dict]] = field(default_factory=dict)
    sim_misses: int = 0
    sim_rejected: dict[str, int] = field(default_factory=dict)
    vehicle_lost: str | None = None

    def estimate_error(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, x - x_hat) at the stamps both have (LoopMonitor.estimate_error)."""
        common = sorted(set(self.truth.values) & set(self.estimate.values))
        error = np.array([np.subtract(self.truth.values[s], self.estimate.values[s])
                          for s in common]).reshape(-1, 4)
        return np.array(common, dtype=np.int64), error


def run_core_loop(end_time: float, sim: Mapping[str, object] | None = None,
                  observer: Mapping[str, object] | None = None,
                  controller: Mapping[str, object] | None = None) -> CoreLoopRun:
    """The lockstep loop until t = end_time (s), without ROS; the parameter dicts are
    run_full_loop's (observer `observer` default luenberger, `none`: the controller on
    ground_truth; controller `controller` default lqr). CoreLoopError for parameters a node
    would refuse."""
    observer_given, controller_given = dict(observer or {}), dict(controller or {})
    observer_given.setdefault('observer', 'luenberger')
    controller_given.setdefault('controller', 'lqr')
    parts = [_built(node, groups, given, build) for node, groups, given, build in (
        ('auv_sim', SIM_GROUPS, {'lockstep': True, 'end_time': end_time, **(sim or {})},
         build_sim),
        ('auv_observer', OBSERVER_GROUPS, observer_given, build_observer),
        ('auv_controller', CONTROLLER_GROUPS, controller_given, build_controller))]
    return _LockstepLoop(*parts).run()


def _built(node: str, groups: ParamGroups, given: Mapping[str, object], build) -> Any:
    """build(NodeParameters(node, groups, given)); a CoreLoopError names `node`."""
    try:
        return build(NodeParameters(node, groups, given))
    except CoreLoopError as exc:
        exc.node = exc.node or node
        raise


class _LockstepLoop:
    """The topics of one lockstep run as a FIFO of (topic, stamp, payload): each message is
    handed to its subscribers in the order the nodes subscribe, and what they publish joins
    the queue. The lockstep nodes compute the same whatever order their messages arrive in
    (auv_observer_node.runner, auv_sim_node.lockstep), so one fixed order reproduces them."""

    def __init__(self, sim: SimCore, estimator: ObserverCore | None,
                 supervisor: ControllerSupervisor) -> None:
        self.sim, self.estimator, self.supervisor = sim, estimator, supervisor
        self.queue: deque[tuple[str, int, Any]] = deque()
        self.result = CoreLoopRun()
        self.now_ns = 0                     # /clock: the newest sample time
        self.last_command: float | None = None
        self.last_command_stamp = 0

    def run(self) -> CoreLoopRun:
        self._publish_sample()
        schedule = self.sim.schedule
        while True:
            while self.queue:
                self._dispatch(*self.queue.popleft())
            if schedule.finished:
                break
            # Nothing answered the current sample: the sim's lockstep_timeout holds the last
            # command and advances (a miss).
            schedule.misses += 1
            self.sim.advance()
            self._publish_sample()
        result = self.result
        result.sim_misses = schedule.misses
        result.sim_rejected = dict(self.sim.rejected)
        result.vehicle_lost = self.sim.plant.lost
        result.diagnostics = self._diagnostics()
        return result

    def _diagnostics(self) -> dict[str, tuple[int, str, dict]]:
        """The nodes' final /diagnostics values that a lockstep run determines (the sim's,
        the observer's and the controller's, as their _publish_diagnostics fill them; the
        wall-time and graph entries of the sim are left out)."""
        sim, schedule = self.sim, self.sim.schedule
        statuses = {'auv_sim': (0, 'end_time reached', {
            'time': f'{schedule.sample_time_ns() * 1e-9:.3f}', 'steps': schedule.step,
            'lockstep': True, 'misses': schedule.misses, 'saturated': sim.saturated,
            'stern_plane_limit': sim.plant.config.stern_plane_limit,
            'rejected_commands': dict(sim.rejected), 'vehicle_lost': sim.plant.lost or ''})}
        if self.estimator is not None:
            runner = self.estimator.runner
            statuses['auv_observer'] = (0, f'running {runner.observer.name}', {
                'observer': runner.observer.name, 'fin_input': runner.fin_input,
                'rejected_inputs': runner.rejections(), 'estimate_events': runner.events()})
        status = self.supervisor.status()
        statuses['auv_controller'] = (int(status.level), status.message, dict(status.values))
        return statuses

    # --- the sim ------------------------------------------------------------------------
    def _publish_sample(self) -> None:
        """SimNode._publish_sample: /clock, depth, imu, ground_truth, stern_plane of t_k."""
        plant, stamp = self.sim.plant, self.sim.schedule.sample_time_ns()
        reading = plant.measure()
        self.now_ns = stamp
        config = plant.config
        self.result.depth.add(stamp, (float(reading.depth),))
        self.result.imu.add(stamp, (float(reading.pitch), float(reading.pitch_rate),
                                    config.pitch_noise_std ** 2,
                                    config.pitch_rate_noise_std ** 2))
        self.queue.append(('depth', stamp, float(reading.depth)))
        self.queue.append(('imu', stamp, (pitch_quaternion(float(reading.pitch)),
                                          float(reading.pitch_rate))))
        self.result.truth_sent.add(stamp, (float(v) for v in plant.state))
        self.queue.append(('ground_truth', stamp, wire_state(plant.state)))
        self.queue.append(('stern_plane', stamp, float(plant.fin_angle)))
        self.sim.schedule.on_sample_published(0.0)

    # --- delivery -----------------------------------------------------------------------
    def _dispatch(self, topic: str, stamp: int, payload: Any) -> None:
        result, estimator, now = self.result, self.estimator, self.now_ns
        if topic == 'depth':
            if estimator is not None:
                self._estimates(estimator.runner.on_depth(stamp, payload, now, True, True))
        elif topic == 'imu':
            if estimator is not None:
                orientation, rate = payload
                self._estimates(estimator.runner.on_imu(
                    stamp, quaternion_pitch(*orientation), rate, now, True, True,
                    orientation=orientation))
        elif topic == 'ground_truth':
            result.truth.add(stamp, payload)
            if estimator is None:           # state feedback: state_estimate remapped here
                self._carry_out(self.supervisor.on_state(payload, stamp, now))
        elif topic == 'stern_plane':
            result.fin.add(stamp, (payload,))
            if estimator is not None:
                self._estimates(deliver_fin_input(estimator, topic, stamp, payload, now))
        elif topic == 'state_estimate':
            result.estimate.add(stamp, payload)
            if estimator is not None:       # the covariance as the message carries it
                self._carry_out(self.supervisor.on_state(
                    payload, stamp, now, carried_covariance(result.covariance.get(stamp))))
        elif topic == 'stern_plane_cmd':
            result.command.add(stamp, (payload,))
            if self.sim.on_command(stamp, COMMAND_NAMES, (payload,)):
                self._publish_sample()       # SimNode._lockstep_advance publishes at once
            if estimator is not None:
                self._estimates(deliver_fin_input(estimator, topic, stamp, payload, now))
        elif topic == 'depth_setpoint':
            result.reference.add(stamp, (payload,))
            self._carry_out(self.supervisor.on_setpoint(payload, stamp, now))

    def _estimates(self, outcome: InputOutcome | None) -> None:
        """ObserverNode._publish: each estimate on state_estimate, then prepare_next."""
        for stamp, estimate in () if outcome is None else outcome.estimates:
            self.result.covariance.setdefault(
                stamp, self.estimator.runner.covariance_at(stamp))
            self.result.estimate_sent.add(stamp, (float(v) for v in estimate))
            self.queue.append(('state_estimate', stamp, wire_state(estimate)))
        if outcome is not None and outcome.estimates:
            self.estimator.runner.prepare_next()

    def _carry_out(self, decision: Decision) -> None:
        """ControllerNode._carry_out: the generated reference, then the command (or the last
        one again for a lockstep republish)."""
        if decision.reference is not None:
            self.queue.append(('depth_setpoint', decision.reference.stamp_ns,
                               float(decision.reference.depth)))
        if decision.command is not None:
            self.last_command = float(decision.command.value)
            self.last_command_stamp = decision.command.stamp_ns
            self.queue.append(('stern_plane_cmd', self.last_command_stamp, self.last_command))
        elif decision.republish and self.last_command is not None:
            self.queue.append(('stern_plane_cmd', self.last_command_stamp, self.last_command))
