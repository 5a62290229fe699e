"""One way to run the closed loop. `LoopSpec` says what runs: controller, observer (`none`: state
feedback, the controller's state_estimate remapped to ground_truth), vehicle profile, node
parameters per node, end time, lockstep or real time, an optional bag (the gated `auv_bag
record`). `LoopRun` starts it (the recorder first, then sim, observer, controller: subprocesses
from their entry points on a ROS domain, or any of them in this process), waits on conditions
and stops it; `run_loop` does all three and returns the `LoopOutcome`: the processes, their
exit codes, the wall time and, if it failed, why.

A run's state is read from the graph and the topics, never from log text:
- the recorder is ready when its subscriptions to the loop's topics are in the graph;
- the run has ended when the sim's /diagnostics status says `end_time reached` (the sim
  publishes that status at once when it has sent its final sample);
- the last messages have reached the bag when the recorder's `~/status` (its newest header
  stamp per topic) shows the final sample on every topic the loop publishes at each step; the
  same holds for every node added to the run that has a `newest_stamps()` (LoopMonitor).
A process that exits, or a time-out, makes a failed outcome with the tail of its log; nothing
is raised. `Session` (a private context and executor, `wait` on a condition) is shared with
the in-process harness auv_tools.inprocess."""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from auv_model.config_paths import config_dirs, find_config
from auv_ros.messages import stamp_to_ns, status_node, status_values
from auv_tools.launching import (GATED_START_DELAY, NodeProcess, discover_as, entry_point,
                                 loop_topics, node_environment, params_file_options, spawn,
                                 start_node)


def config_file(name: str) -> Path:
    """config/<name> in the first candidate config/ directory that has it
    (auv_model.config_paths; the source tree's path if none has: an error then names it)."""
    return find_config(name) or config_dirs()[0] / name


CONFIG = config_file('lockstep.yaml').parent
LOCKSTEP_PARAMS = CONFIG / 'lockstep.yaml'
ROLES = ('sim', 'observer', 'controller')
ENTRY_POINTS = {'sim': 'auv_sim_node', 'observer': 'auv_observer_node',
                'controller': 'auv_controller_node'}
STATE_FEEDBACK_REMAP = {'state_estimate': 'ground_truth'}     # observer `none`
SIM_STATUS = 'auv_sim'                  # the node of the sim's /diagnostics status (status_node)
END_STATUS = 'end_time reached'         # its message once it has sent the end_time sample
# auv_bag.recorder.BagRecorder's node name and its STATUS_TOPIC (~/status) with STATUS_QOS;
# spelled out here because auv_tools starts the recorder by its entry point, never imports it.
RECORDER_NODE = 'auv_bag_recorder'
RECORDER_STATUS = f'{RECORDER_NODE}/status'
RECORDER_STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
RECORDER_READY_TIMEOUT = 30.0   # s of wall time for `auv_bag record` to subscribe
FINAL_SAMPLE_TIMEOUT = 20.0     # s for the sim's final sample to reach the bag and the monitors
RESPONSE_TIMEOUT = 5.0          # s more for the answers to it (none from a node that rejected it)
SPIN_PERIOD = 0.05              # s, the longest wait of one spin
CHECK_PERIOD = 0.1              # s of wall time between looks at the processes
SAMPLE_TOPICS = ('ground_truth', 'depth', 'imu', 'stern_plane')   # the sim's, every step


def parameter_overrides(values: Mapping[str, object]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


def ros_arguments(params_file: str | Path | Sequence[str | Path] | None = None,
                  remaps: Mapping[str, str] | None = None, namespace: str = '') -> list[str]:
    """`--ros-args` for a node made in this process, as start_node gives a process (one params
    file or several, applied in order: a later one's values win)."""
    args = ['--ros-args', *params_file_options(params_file)]
    for source, target in (remaps or {}).items():
        args += ['-r', f'{source}:={target}']
    return args + (['-r', f'__ns:={namespace}'] if namespace else [])


def lockstep_sim_parameters(duration: float | None, audience: int,
                            start_delay: float = 0.0) -> dict[str, object]:
    """The sim in lockstep until `duration` (None: no end), holding t = 0 until `audience`
    ground_truth subscribers are there, then `start_delay` s of wall time."""
    return {'lockstep': True, **({'end_time': duration} if duration else {}),
            'lockstep_min_subscribers': audience, 'lockstep_start_delay': start_delay}


def log_tail(process: NodeProcess, lines: int = 3) -> str:
    """The last `lines` non-empty lines of a process's log, on one line."""
    text = [line for line in process.output().splitlines() if line.strip()]
    return ' / '.join(text[-lines:]) or 'no output'


def first_exit(processes: Iterable[NodeProcess]) -> str | None:
    """'NAME exited CODE: log tail' for the first of `processes` that has exited, else None."""
    for process in processes:
        code = process.process.poll()
        if code is not None:
            return f'{process.name} exited {code}: {log_tail(process)}'
    return None


def final_sample_bound_ns(status: Mapping[str, str], stamp_ns: int) -> int:
    """From the sim's final /diagnostics status (stamped `stamp_ns`): a stamp its final sample
    reaches and no earlier sample does, half a period below the final sample time it reports
    (lockstep) or, in real time, below the status's own stamp (taken right after it sent the
    final sample)."""
    steps = int(status.get('steps', 0))
    time_ns = round(float(status.get('time', 0.0)) * 1e9)
    half_period = time_ns // (2 * steps) if steps > 0 else 0
    reference = time_ns if status.get('lockstep') == 'True' else stamp_ns
    return reference - half_period


def not_reached(newest: Mapping[str, int], topics: Iterable[str], bound_ns: int) -> list[str]:
    """The topics whose newest stamp in `newest` is below `bound_ns`."""
    return [topic for topic in topics if newest.get(topic, -1) < bound_ns]


class Session:
    """Nodes on one private rclpy context (on `domain`; default ROS_DOMAIN_ID) and one
    executor; `wait` spins them until a condition holds."""

    def __init__(self, domain: int | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []

    def add(self, factory: Callable[..., Node], **kwargs) -> Node:
        node = factory(context=self.context, **kwargs)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def wait(self, condition: Callable[[], bool], wall_timeout: float | None = None,
             check: Callable[[], str | None] | None = None) -> str | None:
        """Spin until condition() holds: None. Else why not: check()'s answer (looked at every
        CHECK_PERIOD s), or the time-out after `wall_timeout` s (None: never)."""
        start = next_check = time.monotonic()
        while not condition():
            now = time.monotonic()
            if check is not None and now >= next_check:
                problem = check()
                if problem:
                    return problem
                next_check = now + CHECK_PERIOD
            if wall_timeout is not None and now - start > wall_timeout:
                return f'not met within {wall_timeout:g} s of wall time'
            self.executor.spin_once(timeout_sec=SPIN_PERIOD)
        return None

    def spin_until(self, condition: Callable[[], bool], wall_timeout: float = 60.0) -> None:
        """wait(), raising TimeoutError when the condition is not met in time."""
        problem = self.wait(condition, wall_timeout)
        if problem:
            raise TimeoutError(f'condition {problem}')

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.nodes.clear()
        rclpy.try_shutdown(context=self.context)


class LoopWatcher(Node):
    """Watches a run from this process: the sim's /diagnostics, the recorder's status, the
    graph. Subscribes to no loop topic (a lockstep sim counts its ground_truth audience)."""

    def __init__(self, recorder_status: str | None = None, **kwargs) -> None:
        # No /rosout publisher: a campaign runs one watcher per parallel run in one process,
        # and rcl warns when two nodes of one name register one.
        super().__init__('auv_loop_watcher', start_parameter_services=False, enable_rosout=False,
                         **kwargs)
        self.sim_status: dict[str, str] = {}       # the values of the sim's latest status
        self.sim_message = ''
        self.finished = False                      # the sim reported end_time
        self.final_bound_ns: int | None = None     # see final_sample_bound_ns
        self.recorder_newest: dict[str, int] = {}  # the recorder's newest stamp per topic
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        if recorder_status:
            self.create_subscription(DiagnosticArray, recorder_status, self._on_recorder,
                                     RECORDER_STATUS_QOS)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status_node(status.name) != SIM_STATUS:
                continue
            self.sim_status = status_values(status)
            self.sim_message = status.message
            if status.message == END_STATUS and not self.finished:
                self.finished = True
                self.final_bound_ns = final_sample_bound_ns(self.sim_status,
                                                            stamp_to_ns(msg.header.stamp))

    def _on_recorder(self, msg: DiagnosticArray) -> None:
        suffix = ' newest_stamp_ns'
        for status in msg.status:
            self.recorder_newest = {kv.key[:-len(suffix)]: int(kv.value)
                                    for kv in status.values if kv.key.endswith(suffix)}

    def not_subscribed(self, node_name: str, topics: Iterable[str]) -> list[str]:
        """The topics on which the graph shows no subscription of the node `node_name`."""
        return [topic for topic in topics
                if not any(info.node_name == node_name
                           for info in self.get_subscriptions_info_by_topic(topic))]

    def describe_sim(self) -> str:
        if not self.sim_status:
            return 'no status from the sim yet'
        return f'at t = {self.sim_status.get("time", "?")} s, {self.sim_message}'


@dataclass(frozen=True)
class LoopSpec:
    """What one run of the loop is."""

    # None: no `controller` / `observer` override (the params files' or the node's default)
    controller: str | None = 'lqr'
    observer: str | None = 'luenberger'  # 'none': state feedback on ground_truth
    profile: str | None = None           # vehicle_profile of every node (None: their default)
    duration: float | None = 30.0        # the sim's end_time, s of vehicle time (None: no end)
    lockstep: bool = True                # False: real time at the sim's rates
    sim: Mapping[str, object] = field(default_factory=dict)   # -p per node, over the runner's
    observer_params: Mapping[str, object] = field(default_factory=dict)
    controller_params: Mapping[str, object] = field(default_factory=dict)
    bag: Path | None = None              # record the run here (the gated recorder)
    in_process: frozenset[str] = frozenset()      # roles run in this process, not as one
    # per role, one file or several (applied in order); None: lockstep.yaml in lockstep
    params_files: Mapping[str, str | Sequence[str]] | None = None
    # per role, the command to run instead of its entry point (a wrapper of the same node)
    commands: Mapping[str, Sequence[str]] = field(default_factory=dict)
    namespace: str = ''                  # of every node (and the recorder)
    wall_timeout: float | None = None    # s for the whole run; None: max(60, 10 x duration)
    # s during which the sim's time may not advance (its /diagnostics) before the run fails;
    # with wall_timeout None it is then the only limit (a slow run on a loaded machine goes
    # on as long as it progresses)
    stall_timeout: float | None = None

    @property
    def state_feedback(self) -> bool:
        return self.observer == 'none'

    @property
    def roles(self) -> list[str]:
        return [r for r in ROLES if not (r == 'observer' and self.state_feedback)]

    def topics(self) -> list[str]:
        """The topics the loop publishes at every step besides ground_truth (the gate)."""
        return loop_topics(not self.state_feedback,
                           self.controller_params.get('reference.type', 'setpoint')
                           != 'setpoint')

    def answer_topics(self) -> list[str]:
        """The topics the observer and the controller publish at every step (resolved)."""
        return [self.resolve(t) for t in self.topics() if t != '/clock'
                and t not in SAMPLE_TOPICS]

    def resolve(self, topic: str) -> str:
        return topic if topic.startswith('/') else f'{self.namespace.rstrip("/")}/{topic}'

    def timeout(self) -> float | None:
        if self.wall_timeout is not None:
            return self.wall_timeout
        if self.stall_timeout is not None:
            return None
        return max(60.0, self.duration * 10.0) if self.duration else None

    def params_file(self, role: str) -> str | None:
        """The role's one params file (None: none); ValueError if it has several."""
        files = self.role_params_files(role)
        if len(files) > 1:
            raise ValueError(f'{role} has {len(files)} params files: use role_params_files')
        return files[0] if files else None

    def role_params_files(self, role: str) -> list[str]:
        """The role's params files, in the order they apply (a later one's values win)."""
        if self.params_files is None:
            return [str(LOCKSTEP_PARAMS)] if self.lockstep else []
        files = self.params_files.get(role) or []
        return [str(files)] if isinstance(files, (str, Path)) else [str(f) for f in files]

    def node_parameters(self, role: str, audience: int, gated: bool = False
                        ) -> dict[str, object]:
        """The `-p` parameters of a role; the sim holds t = 0 for `audience` ground_truth
        subscribers in lockstep (and GATED_START_DELAY s more when the run is recorded or
        `gated`: watched by nodes of this process)."""
        profile = {'vehicle_profile': self.profile} if self.profile else {}
        if role == 'sim':
            if self.lockstep:
                base = lockstep_sim_parameters(
                    self.duration, audience,
                    GATED_START_DELAY if self.bag or gated else 0.0)
            else:
                base = {'lockstep': False, **({'end_time': self.duration}
                                              if self.duration else {})}
            return {**base, **profile, **self.sim}
        if role == 'observer':
            chosen = {'observer': self.observer} if self.observer is not None else {}
            return {**chosen, **profile, **self.observer_params}
        chosen = {'controller': self.controller} if self.controller is not None else {}
        return {**chosen, **profile, **self.controller_params}


@dataclass
class LoopOutcome:
    failed: str | None = None            # why the run did not reach its end; None: it did
    wall: float = 0.0                    # s of wall time from the start to the end (or failure)
    processes: list[NodeProcess] = field(default_factory=list)
    exit_codes: dict[str, int] = field(default_factory=dict)
    sim_status: dict[str, str] = field(default_factory=dict)   # the sim's last /diagnostics
    nodes: dict[str, Node] = field(default_factory=dict)       # roles run in this process

    @property
    def clean(self) -> bool:
        """Reached its end and every process exited with 0."""
        return self.failed is None and not any(self.exit_codes.values())


def _node_class(role: str) -> type[Node]:
    if role == 'sim':
        from auv_sim_node.node import SimNode
        return SimNode
    if role == 'observer':
        from auv_observer_node.node import ObserverNode
        return ObserverNode
    from auv_controller_node.node import ControllerNode
    return ControllerNode


class LoopRun:
    """One run: `add` nodes of this process (before `start`), `start`, `wait` or
    `wait_for_end`, `stop` (also on leaving a `with` block). `outcome` says how it went."""

    def __init__(self, spec: LoopSpec, log_dir: Path | None = None,
                 domain: int | None = None, watch: bool | None = None) -> None:
        """`watch`: add the LoopWatcher (None: when the run has an end or a bag; a run without
        either, a benchmark's, then has no node of the runner's own in its executor)."""
        self.spec = spec
        self._log_dir = Path(log_dir) if log_dir else None
        self.env = node_environment() if domain is None else node_environment(
            ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        if domain is not None:
            discover_as(self.env)
        self.session = Session(domain)
        status = spec.resolve(RECORDER_STATUS) if spec.bag is not None else None
        if watch is None:
            watch = bool(spec.duration)
        watch = watch or spec.bag is not None
        self.watcher: LoopWatcher | None = self.session.add(
            LoopWatcher, recorder_status=status) if watch else None
        self.added: list[Node] = []
        self.nodes: dict[str, Node] = {}
        self.recorder: NodeProcess | None = None
        self.processes: list[NodeProcess] = []       # the loop's (not the recorder)
        self.outcome = LoopOutcome()
        self._start: float | None = None
        self._end: float | None = None
        self._stopped = False
        self._progress: tuple[object, float] | None = None    # (sim time, when it last moved)

    def __enter__(self) -> LoopRun:
        return self

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

    @property
    def log_dir(self) -> Path:
        if self._log_dir is None:
            self._log_dir = Path(tempfile.mkdtemp(prefix='auv_loop_'))
        self._log_dir.mkdir(parents=True, exist_ok=True)
        return self._log_dir

    def add(self, factory: Callable[..., Node], **kwargs) -> Node:
        """A node of this process in the run's context (a monitor, a stand-in)."""
        node = self.session.add(factory, **kwargs)
        self.added.append(node)
        return node

    def fail(self, reason: str) -> bool:
        """Mark the run failed (the first reason stays) and end its wall time; False."""
        if self.outcome.failed is None:
            self.outcome.failed = reason
            self._end = time.monotonic()
        return False

    def _audience(self) -> int:
        """ground_truth subscribers the lockstep sim waits for: the recorder, the controller
        with state feedback, and the nodes added here that subscribe to it."""
        truth = self.spec.resolve('ground_truth')
        added = sum(1 for node in self.added for s in node.subscriptions
                    if s.topic_name == truth)
        return int(self.spec.bag is not None) + int(self.spec.state_feedback) + added

    def start(self) -> bool:
        """The recorder (until its subscriptions are in the graph), then sim, observer (not
        for `none`) and controller. False, with outcome.failed, if the recorder fails."""
        spec = self.spec
        self._start = time.monotonic()
        if spec.bag is not None:
            self.recorder = self._start_recorder()
            topics = [spec.resolve(t) for t in (spec.topics() if spec.lockstep
                                                else ['ground_truth', *spec.topics()])]
            problem = self.session.wait(
                lambda: not self.watcher.not_subscribed(RECORDER_NODE, topics),
                RECORDER_READY_TIMEOUT, lambda: first_exit([self.recorder]))
            if problem:
                if not problem.startswith(self.recorder.name):
                    problem = (f'{self.recorder.name} did not start (no subscriptions in the '
                               f'graph within {RECORDER_READY_TIMEOUT:g} s)')
                return self.fail(problem)
        audience = self._audience()
        # In lockstep, nodes added here (monitors) must hear the observer's and the
        # controller's first answers too: those start first, and the sim (which holds t = 0)
        # only once every such subscription has matched its publisher. The recorder has its
        # own gate.
        roles = spec.roles
        if spec.lockstep and self._answer_topics():
            roles = [r for r in roles if r != 'sim'] + ['sim']
        for role in roles:
            if role == 'sim' and roles[0] != 'sim' and not self.wait(
                    self._answers_matched, RECORDER_READY_TIMEOUT,
                    'the observer and controller matched by the nodes added here'):
                return False
            parameters = spec.node_parameters(role, audience, roles[0] != 'sim')
            remaps = STATE_FEEDBACK_REMAP if role == 'controller' and spec.state_feedback \
                else {}
            files = spec.role_params_files(role)
            if role in spec.in_process:
                self.nodes[role] = self.session.add(
                    _node_class(role), parameter_overrides=parameter_overrides(parameters),
                    cli_args=ros_arguments(files, remaps, spec.namespace))
            else:
                command = spec.commands.get(role)
                self.processes.append(start_node(
                    ENTRY_POINTS[role], parameters, remaps, self.log_dir, files,
                    ros_arguments(namespace=spec.namespace)[1:], self.env,
                    list(command) if command else None))
        return True

    def _answer_topics(self) -> list[tuple[Node, str]]:
        """(added node, topic) for each subscription of a node added here to a topic that the
        observer or the controller of this run publishes."""
        answers = set(self.spec.answer_topics())
        return [(node, s.topic_name) for node in self.added for s in node.subscriptions
                if s.topic_name in answers]

    def _answers_matched(self) -> bool:
        return all(node.count_publishers(topic) > 0 for node, topic in self._answer_topics())

    def _start_recorder(self) -> NodeProcess:
        spec = self.spec
        options = ['--use-sim-time', '--lockstep-gate', *spec.topics()] if spec.lockstep \
            else []
        namespace = ros_arguments(namespace=spec.namespace) if spec.namespace else []
        return spawn('auv_bag record', [entry_point('auv_bag'), 'record', '-o', str(spec.bag),
                                        *options, *namespace],
                     self.log_dir / 'auv_bag_record.log', self.env)

    def _check(self) -> str | None:
        return first_exit([*([self.recorder] if self.recorder else []), *self.processes]) \
            or self._stalled()

    def _stalled(self) -> str | None:
        """A failure when the sim's reported time has not advanced for spec.stall_timeout s
        (from the start of the run while it has reported none)."""
        stall, watcher = self.spec.stall_timeout, self.watcher
        if stall is None or watcher is None or watcher.finished:
            return None
        now = time.monotonic()
        sim_time = watcher.sim_status.get('time') if watcher.sim_status else None
        if self._progress is None or self._progress[0] != sim_time:
            self._progress = (sim_time, now)
            return None
        if now - self._progress[1] > stall:
            return f'the sim made no progress for {stall:g} s of wall time ' \
                   f'({watcher.describe_sim()})'
        return None

    def wait(self, condition: Callable[[], bool], timeout: float | None = None,
             what: str = 'the condition') -> bool:
        """Spin until condition() holds: True. False, with outcome.failed, when a process
        exits first or after `timeout` s (default: what is left of the run's wall_timeout)."""
        if self.outcome.failed is not None:
            return False
        limit = self.spec.timeout()
        if timeout is None and limit is not None and self._start is not None:
            timeout = max(0.0, self._start + limit - time.monotonic())
        problem = self.session.wait(condition, timeout, self._check)
        if problem is None:
            return True
        if problem.startswith('not met'):
            elapsed = time.monotonic() - (self._start or time.monotonic())
            problem = f'timed out after {elapsed:.0f} s of wall time waiting for {what}'
            if self.watcher is not None:
                problem += f'; sim: {self.watcher.describe_sim()}'
        return self.fail(problem)

    def _sinks(self) -> list[tuple[str, Callable[[], Mapping[str, int]], bool]]:
        """(name, newest stamps per topic, whether every topic is expected) of the bag and
        of the added nodes that report what they received."""
        sinks = [('the bag', lambda: self.watcher.recorder_newest, True)] \
            if self.spec.bag is not None else []
        return sinks + [(node.get_name(), node.newest_stamps, False) for node in self.added
                        if callable(getattr(node, 'newest_stamps', None))]

    def _missing(self, topics: list[str], bag_topics: list[str]) -> list[str]:
        """Where the final sample has not arrived yet: 'SINK (topics)'."""
        bound = self.watcher.final_bound_ns
        missing = []
        for name, newest_of, everything in self._sinks():
            newest = newest_of()
            wanted = bag_topics if everything else [t for t in topics if t in newest]
            late = not_reached(newest, wanted, bound)
            if late:
                missing.append(f'{name} ({", ".join(late)})')
        return missing

    def wait_for_end(self) -> bool:
        """Until the sim reports end_time and its final sample, and the answers to it, have
        reached the bag and the added monitors. False, with outcome.failed, if not."""
        if not self.spec.duration or self.watcher is None:
            raise ValueError('wait_for_end needs a LoopSpec with a duration (end_time) and '
                             'the watcher')
        if not self.wait(lambda: self.watcher.finished, what='the sim to reach end_time'):
            return False
        spec = self.spec
        samples = [spec.resolve(t) for t in SAMPLE_TOPICS]
        answers = spec.answer_topics()
        in_bag = [*samples, '/diagnostics']
        problem = self.session.wait(lambda: not self._missing(samples, in_bag),
                                    FINAL_SAMPLE_TIMEOUT, self._check)
        if problem:
            missing = self._missing(samples, in_bag)
            if missing:
                problem = (f'the final sample did not reach {", ".join(missing)} within '
                           f'{FINAL_SAMPLE_TIMEOUT:g} s')
            return self.fail(problem)
        # A node that rejected the final sample (a diverged run) answers nothing: not waited
        # for longer than RESPONSE_TIMEOUT, and not a failure.
        self.session.wait(lambda: not self._missing(answers, answers), RESPONSE_TIMEOUT)
        self._end = time.monotonic()
        return True

    def stop(self) -> LoopOutcome:
        """SIGINT to the loop's processes together, then to the recorder, which may still
        take what is in flight; the nodes of this process destroyed (their data kept)."""
        if self._stopped:
            return self.outcome
        self._stopped = True
        now = time.monotonic()
        self.outcome.wall = (self._end or now) - (self._start or now)
        for process in self.processes:
            process.interrupt()
        for process in self.processes:
            process.stop()
        if self.recorder is not None:
            self.recorder.stop()
        self.outcome.processes = [*([self.recorder] if self.recorder else []),
                                  *self.processes]
        self.outcome.exit_codes = {p.name: p.returncode for p in self.outcome.processes}
        self.outcome.sim_status = dict(self.watcher.sim_status) if self.watcher else {}
        self.outcome.nodes = dict(self.nodes)
        self.session.close()
        return self.outcome


def run_loop(spec: LoopSpec, log_dir: Path | None = None, domain: int | None = None,
             nodes: Sequence[Callable[..., Node]] = ()) -> tuple[LoopOutcome, list[Node]]:
    """Start the run (with `nodes` made in this process first), wait for its end, stop it:
    the outcome and the added nodes (destroyed, their data kept). Whatever goes wrong is in
    outcome.failed, never raised (but KeyboardInterrupt)."""
    added: list[Node] = []
    with LoopRun(spec, log_dir, domain) as run:
        try:
            added += [run.add(factory) for factory in nodes]
            if run.start():
                run.wait_for_end()
        except Exception as exc:           # a node that refused its parameters, ...
            run.fail(f'{type(exc).__name__}: {exc}')
    return run.outcome, added
