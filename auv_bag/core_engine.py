"""`auv_bag campaign --engine core`: a campaign run through the ROS-free lockstep loop
(auv_tools.core_loop.run_core_loop, bit for bit the nodes' loop:
tests/test_core_loop_equivalence.py) instead of the nodes, written to a bag in the recorder's
layout so that `analyze`, `play`, `reestimate` and the campaign report read it unchanged.

What a run is given: the parameters the nodes path gives each node (auv_tools.run.LoopSpec's
`node_parameters` for the recorded lockstep run, over config/lockstep.yaml's section of the
node), so the same RunSpec gives the same parameter values on both engines. A parameter a node
refuses at start-up (CoreLoopError, naming the node) is the run's failure, in the words the
nodes path reports it: `<entry point> cannot start: <reason>` (`campaign.startup_refusal`
reduces the nodes path's `exited 2: ... cannot start: ...` log tail to the same sentence).

The bag (BagWriter, auv_bag.bagfile: NAME/NAME_0.mcap and metadata.yaml) holds what the
recorder records of a lockstep run, messages built with auv_ros.messages' fill_* functions (the
nodes' own) and serialised with rclpy.serialization (no rclpy.init, no DDS):
- /clock, /depth, /imu, /ground_truth, /stern_plane of every sample, log time its stamp;
- /state_estimate (with the observer's error covariance, as the observer node publishes it;
  not for observer `none`), /stern_plane_cmd and /depth_setpoint (when the controller
  generates the reference), log time one sample period after the stamp (the sim's clock once
  the answer has advanced it: the recorder's median in a nodes run, which varies from run to
  run by a period or more, so the command latency columns are the one thing that differ);
- /parameter_events: one event per node (stamp 0) declaring every parameter it ran with;
- /diagnostics: each node's final status at end_time, the values a lockstep run determines
  (core_loop's `diagnostics`; no wall-time or graph entries);
- metadata.yaml's custom_data: `engine: core` and the campaign run's name."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import yaml
from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg

from auv_bag.analyze import BagData, Decoder
from auv_bag.bagfile import BagWriter
from auv_bag.campaign_spec import RunResult, RunSpec, analyse_bag, loop_spec
from auv_bag.metadata import qos_to_dict
from auv_controller_node.parameters import PARAMETER_GROUPS as CONTROLLER_GROUPS
from auv_observer_node.parameters import PARAMETER_GROUPS as OBSERVER_GROUPS
from auv_ros.messages import (STATUS_WHAT, SUITE_QOS, depth_message, diagnostic_array,
                              fill_depth, fill_odometry, fill_odometry_covariance,
                              fill_pitch_imu, fill_stamp, fill_stern_plane, ns_to_stamp,
                              odometry_message, pitch_imu_message, status_name,
                              stern_plane_template)
from auv_sim_node.parameters import PARAMETER_GROUPS as SIM_GROUPS
from auv_tools.core_loop import (CoreLoopError, CoreLoopRun, NodeParameters, ROS_PARAMETERS,
                                 build_sim, run_core_loop)
from auv_tools.run import ENTRY_POINTS, LOCKSTEP_PARAMS, LoopSpec

ENGINES = ('nodes', 'core')
BAGS = ('all', 'failed', 'none')        # --bags: which core runs get a bag (execute_core)
ENGINE_KEY = 'engine'                   # metadata.yaml custom_data: which engine wrote the bag
NODE_ROLES = {'auv_sim': 'sim', 'auv_observer': 'observer', 'auv_controller': 'controller'}
GROUPS = {'auv_sim': SIM_GROUPS, 'auv_observer': OBSERVER_GROUPS,
          'auv_controller': CONTROLLER_GROUPS}
LEVELS = {0: b'\x00', 1: b'\x01', 2: b'\x02', 3: b'\x03'}      # diagnostic_msgs levels
KINDS = {'double': Parameter.Type.DOUBLE, 'double_array': Parameter.Type.DOUBLE_ARRAY,
         'integer': Parameter.Type.INTEGER, 'bool': Parameter.Type.BOOL,
         'string': Parameter.Type.STRING}
DIAGNOSTICS_QOS = {**qos_to_dict(SUITE_QOS), 'depth': 10}   # the nodes' /diagnostics publisher
PARAMETER_EVENTS_QOS = {**qos_to_dict(SUITE_QOS), 'depth': 1000}


def params_file_values(role: str, path: Path = LOCKSTEP_PARAMS) -> dict[str, object]:
    """The ros__parameters of `role`'s node in a params file (its `/**/<node>` section)."""
    node = {'sim': 'auv_sim', 'observer': 'auv_observer', 'controller': 'auv_controller'}[role]
    sections = yaml.safe_load(Path(path).read_text()) or {}
    values: dict[str, object] = {}
    for key, section in sections.items():
        if str(key).rsplit('/', 1)[-1] == node:
            values.update((section or {}).get('ros__parameters') or {})
    return values


def node_parameters(spec: RunSpec, bag: Path | None = None) -> dict[str, dict[str, object]]:
    """{role: parameters} exactly as the nodes path gives them to the nodes of the recorded
    lockstep run (lockstep.yaml under LoopSpec.node_parameters); the observer only when one
    runs (`none`: {'observer': 'none'}, no node)."""
    loop: LoopSpec = loop_spec(spec, bag if bag is not None else Path('bag'))
    audience = int(loop.bag is not None) + int(loop.state_feedback)   # LoopRun._audience
    given = {role: {**params_file_values(role), **loop.node_parameters(role, audience)}
             for role in loop.roles}
    given.setdefault('observer', {'observer': 'none'})
    return given


def refusal_text(exc: CoreLoopError) -> str:
    """A start-up refusal as the nodes path reports it: `<entry point> cannot start: ...`."""
    role = NODE_ROLES.get(exc.node or '', 'controller')
    return f'{ENTRY_POINTS[role]} cannot start: {exc}'


def execute_core(spec: RunSpec, output: Path, bags: str = 'failed') -> RunResult:
    """One run through the core loop, analysed from its arrays (run_data: what its bag
    decodes to, so the same Analysis as campaign_spec.analyse_bag on the bag, bit for bit), its bag
    written to output/bags/NAME for `bags` `all` runs, `failed` the failed or diverged ones
    (to replay them), `none` never. A failure is in the result, never raised. Runs in a
    worker process of the campaign's pool."""
    import time

    if bags not in BAGS:
        raise ValueError(f'bags must be one of {BAGS}, not {bags!r}')
    bag = output / 'bags' / spec.name
    start = time.monotonic()
    given = node_parameters(spec, bag)
    try:
        run = run_core_loop(spec.duration, given['sim'], given['observer'],
                            given['controller'])
    except CoreLoopError as exc:
        result = RunResult(spec, bag, failed=refusal_text(exc))
        if exc.node != 'auv_sim':
            messages = refused_messages(given)
            analyse_bag(result, data=messages_data(bag, messages))
            if bags != 'none':
                write_messages(bag, messages, spec)
        result.wall = time.monotonic() - start
        return result
    except Exception as exc:                 # reported, never dropped
        return RunResult(spec, bag, failed=f'{type(exc).__name__}: {exc}',
                         wall=time.monotonic() - start)
    result = RunResult(spec, bag)
    analyse_bag(result, data=run_data(bag, run, given))
    failed = result.failed is not None or result.analysis is None or result.analysis.diverged
    if bags == 'all' or (bags == 'failed' and failed):
        write_bag(bag, run, given, spec)
    result.wall = time.monotonic() - start
    return result


def _period_ns(given: Mapping[str, Mapping[str, object]]) -> int:
    """The sample period of the run (ns): the sim's sensor_rate."""
    sensor_rate = NodeParameters('auv_sim', SIM_GROUPS, given['sim']).value('sensor_rate')
    return round(1e9 / float(sensor_rate))                   # type: ignore[arg-type]


def _node_messages(run: CoreLoopRun, given: Mapping[str, Mapping[str, object]],
                   period_ns: int) -> list[tuple[str, int, int, object]]:
    """(topic, log time, stamp, message) of the nodes' /parameter_events declarations (t = 0)
    and final /diagnostics statuses (one period after the last sample), in bag order."""
    nodes = ['auv_sim', *(['auv_observer'] if 'auv_observer' in run.diagnostics else []),
             'auv_controller']
    messages: list[tuple[str, int, int, object]] = [
        ('/parameter_events', 0, 0, parameter_event(node, given[NODE_ROLES[node]]))
        for node in nodes]
    end = max(run.truth.values, default=0)
    for node in nodes:
        level, message, values = run.diagnostics[node]
        messages.append(('/diagnostics', end + period_ns, end, diagnostic_array(
            status_name(node, STATUS_WHAT[node]), LEVELS.get(level, b'\x02'), message, values,
            ns_to_stamp(end))))
    return messages


def run_data(path: Path, run: CoreLoopRun, given: Mapping[str, Mapping[str, object]]) \
        -> BagData:
    """What load_bag decodes from write_bag's bag of the run, built from its arrays: the
    traces as the subscribers read them (truth and estimate after the quaternion round trip,
    core_loop.wire_state), the command latency of write_bag's log times (one period), the
    parameter events and statuses decoded as load_bag decodes them (analyze.Decoder)."""
    period_ns = _period_ns(given)
    decoder = Decoder(path)
    for topic, log_time, _, message in _node_messages(run, given, period_ns):
        decoder.add(topic, message, log_time)
    decoder.data.command_latency_ns = [period_ns] * len(run.command.values)
    return decoder.finish({'truth': run.truth.values, 'estimate': run.estimate.values,
                           'fin': run.fin.values, 'command': run.command.values,
                           'setpoint': run.reference.values})


def parameter_event(node: str, given: Mapping[str, object]) -> ParameterEvent:
    """The node's declarations as /parameter_events carries them: every declared parameter
    at the value the run used (defaults with `given` on top)."""
    params = NodeParameters(node, GROUPS[node], given)
    event = ParameterEvent(node=f'/{node}')
    for name, spec in params.specs.items():
        value = params.value(name)
        if spec.kind == 'double':
            value = float(value)
        elif spec.kind == 'double_array':
            value = [float(v) for v in value]
        event.new_parameters.append(
            Parameter(name, KINDS[spec.kind], value).to_parameter_msg())
    for name in ROS_PARAMETERS & set(given):
        event.new_parameters.append(Parameter(name, value=given[name]).to_parameter_msg())
    return event


def write_bag(path: Path, run: CoreLoopRun, given: Mapping[str, Mapping[str, object]],
              spec: RunSpec) -> None:
    """The core run's topics as the recorder writes them (module docstring)."""
    period_ns = _period_ns(given)
    messages: list[tuple[int, int, str, bytes, int]] = []      # (log, order, topic, data, pub)

    def add(topic: str, log_time: int, stamp: int, data: bytes) -> None:
        messages.append((log_time, len(messages), topic, data, stamp))

    clock, depth, imu = ClockMsg(), depth_message(), pitch_imu_message()
    truth, fin = odometry_message(), stern_plane_template()
    for stamp, (value,) in sorted(run.depth.values.items()):
        fill_stamp(clock.clock, stamp)
        add('/clock', stamp, stamp, serialize_message(clock))
        add('/depth', stamp, stamp, serialize_message(fill_depth(depth, value, stamp)))
    for stamp, (pitch, rate, pitch_var, rate_var) in sorted(run.imu.values.items()):
        add('/imu', stamp, stamp, serialize_message(
            fill_pitch_imu(imu, stamp, pitch, rate, pitch_var, rate_var)))
    for stamp, state in sorted(run.truth_sent.values.items()):
        add('/ground_truth', stamp, stamp, serialize_message(fill_odometry(truth, state, stamp)))
    for stamp, (angle,) in sorted(run.fin.values.items()):
        add('/stern_plane', stamp, stamp, serialize_message(fill_stern_plane(fin, angle, stamp)))
    estimate, command, setpoint = odometry_message(), stern_plane_template(), depth_message()
    for stamp, state in sorted(run.estimate_sent.values.items()):
        fill_odometry_covariance(estimate, run.covariance.get(stamp))
        add('/state_estimate', stamp, stamp,
            serialize_message(fill_odometry(estimate, state, stamp)))
    for stamp, (angle,) in sorted(run.command.values.items()):
        add('/stern_plane_cmd', stamp + period_ns, stamp,
            serialize_message(fill_stern_plane(command, angle, stamp)))
    for stamp, (value,) in sorted(run.reference.values.items()):
        add('/depth_setpoint', stamp + period_ns, stamp,
            serialize_message(fill_depth(setpoint, value, stamp)))
    for topic, log_time, stamp, message in _node_messages(run, given, period_ns):
        add(topic, log_time, stamp, serialize_message(message))
    types = {'/clock': 'rosgraph_msgs/msg/Clock', '/depth': 'geometry_msgs/msg/PointStamped',
             '/imu': 'sensor_msgs/msg/Imu', '/ground_truth': 'nav_msgs/msg/Odometry',
             '/stern_plane': 'sensor_msgs/msg/JointState',
             '/state_estimate': 'nav_msgs/msg/Odometry',
             '/stern_plane_cmd': 'sensor_msgs/msg/JointState',
             '/depth_setpoint': 'geometry_msgs/msg/PointStamped',
             '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
             '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
    qos = {'/diagnostics': DIAGNOSTICS_QOS, '/parameter_events': PARAMETER_EVENTS_QOS}
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = BagWriter(path)
    try:
        for topic in dict.fromkeys(m[2] for m in messages):
            writer.add_topic(topic, types[topic], [qos.get(topic, qos_to_dict(SUITE_QOS))])
        for log_time, _, topic, data, stamp in sorted(messages, key=lambda m: m[:2]):
            writer.write(topic, data, log_time, stamp)
        writer.metadata.custom_data = {ENGINE_KEY: 'core', 'run': spec.name}
    finally:
        writer.close()


Message = tuple[str, str, object]           # (topic, type, message object)


def refused_messages(given: Mapping[str, Mapping[str, object]]) -> list[Message]:
    """(topic, type, message) of a run whose observer or controller refused to start, as the
    gated recorder records it then (all at t = 0): the sim, which did start, holds t = 0 for
    want of an audience and publishes its first sample (depth, imu, stern_plane, /clock;
    ground_truth is not recorded before the gate opens, which it never does) and its
    status."""
    sim = build_sim(NodeParameters('auv_sim', SIM_GROUPS, {'lockstep': True, **given['sim']}))
    plant, config = sim.plant, sim.plant.config
    reading = plant.measure()
    status = diagnostic_array(status_name('auv_sim', STATUS_WHAT['auv_sim']), LEVELS[0],
                              'running', {
        'time': '0.000', 'steps': 0, 'lockstep': True, 'misses': 0, 'saturated': 0,
        'stern_plane_limit': config.stern_plane_limit, 'rejected_commands': {},
        'vehicle_lost': ''}, ns_to_stamp(0))
    return [
        ('/clock', 'rosgraph_msgs/msg/Clock', ClockMsg()),
        ('/depth', 'geometry_msgs/msg/PointStamped',
         fill_depth(depth_message(), float(reading.depth), 0)),
        ('/imu', 'sensor_msgs/msg/Imu', fill_pitch_imu(
            pitch_imu_message(), 0, float(reading.pitch), float(reading.pitch_rate),
            config.pitch_noise_std ** 2, config.pitch_rate_noise_std ** 2)),
        ('/stern_plane', 'sensor_msgs/msg/JointState',
         fill_stern_plane(stern_plane_template(), float(plant.fin_angle), 0)),
        ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', status)]


def messages_data(path: Path, messages: list[Message]) -> BagData:
    """What load_bag decodes from write_messages' bag of `messages` (analyze.Decoder)."""
    decoder = Decoder(path)
    for topic, _, message in messages:
        if decoder.wanted(topic):
            decoder.add(topic, message, 0)
    return decoder.finish()


def write_messages(path: Path, messages: list[Message],
                   spec: RunSpec) -> None:
    """A bag of `messages` (refused_messages), each at t = 0."""
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = BagWriter(path)
    try:
        for topic, type_name, message in messages:
            writer.add_topic(topic, type_name, [DIAGNOSTICS_QOS if topic == '/diagnostics'
                                                else qos_to_dict(SUITE_QOS)])
            writer.write(topic, serialize_message(message), 0, 0)
        writer.metadata.custom_data = {ENGINE_KEY: 'core', 'run': spec.name}
    finally:
        writer.close()


def bag_engine(path: Path) -> str:
    """Which engine wrote a bag: its metadata's custom_data `engine` (none: `nodes`, the
    recorder)."""
    from auv_bag.metadata import read_metadata

    info = read_metadata(path)
    return str((info.get('custom_data') or {}).get(ENGINE_KEY, 'nodes'))


# --- the check against the nodes ------------------------------------------------------------

# The recorded arrays compared (BagData's signals: topic -> attribute), and the figures of a
# report row (auv_bag.analyze.Analysis) compared with them. The command latency is not: it is
# the recorder's receive time, which in a nodes run varies by a sample period or more from run
# to run (module docstring).
SIGNALS = {'ground_truth': 'truth', 'state_estimate': 'estimate', 'stern_plane': 'fin',
           'stern_plane_cmd': 'command', 'depth_setpoint': 'setpoint'}
FIGURES = ('controller', 'observer', 'reference', 'duration', 'settling_time',
           'overshoot_percent', 'rise_time', 'steady_state_error', 'iae', 'ise', 'effort',
           'peak_stern_plane', 'max_pitch_deg', 'stern_plane_limit', 'time_at_limit', 'cost_j',
           'estimate_rms', 'lockstep_misses', 'rejected', 'diverged')


def _same(a: object, b: object) -> bool:
    """Equal, NaN equal to NaN (also inside tuples)."""
    import math

    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def compare_runs(core: RunResult, nodes: RunResult) -> dict:
    """How the core run and the nodes run of one RunSpec differ: {'identical', 'worst' (the
    largest |difference| of a recorded value, inf where the stamps differ), 'differences'}.
    Identical means: the same failure text, or no failure and, for every topic of SIGNALS,
    the same stamps and bit-identical values, and every report figure of FIGURES equal."""
    import numpy as np

    differences: list[str] = []
    worst = 0.0
    if core.failed or nodes.failed:
        if core.failed != nodes.failed:
            differences.append(f'failed: core {core.failed!r}, nodes {nodes.failed!r}')
            worst = float('inf')
        return {'identical': not differences, 'worst': worst, 'differences': differences}
    if core.analysis is None or nodes.analysis is None:
        return {'identical': False, 'worst': float('inf'),
                'differences': ['a bag could not be analysed']}
    for topic, attribute in SIGNALS.items():
        a, b = getattr(core.analysis.data, attribute), getattr(nodes.analysis.data, attribute)
        if a.t.shape != b.t.shape or not np.array_equal(a.t, b.t) \
                or a.values.shape != b.values.shape:
            differences.append(f'{topic}: {len(a)} samples on core, {len(b)} on nodes, or '
                               'other stamps')
            worst = float('inf')
        elif not np.array_equal(a.values, b.values, equal_nan=True):
            with np.errstate(invalid='ignore'):
                delta = float(np.nanmax(np.abs(a.values - b.values)))
            differences.append(f'{topic}: values differ by up to {delta:.3g}')
            worst = max(worst, delta)
    misses = nodes.analysis.lockstep_misses
    if misses not in ('0', 'n/a'):
        differences.append(f'the nodes run missed {misses} lockstep sample(s) (a command later '
                           'than the sim\'s lockstep_timeout of wall time, which the lockstep '
                           'loop never is)')
    for name in FIGURES:
        a, b = getattr(core.analysis, name), getattr(nodes.analysis, name)
        if not _same(a, b):
            differences.append(f'{name}: core {a!r}, nodes {b!r}')
    return {'identical': not differences, 'worst': worst, 'differences': differences}


def check_summary(check: dict) -> str:
    """One line of the report on the check against the nodes."""
    runs = check.get('runs', {})
    identical = sum(1 for r in runs.values() if r['identical'])
    worst = max((r['worst'] for r in runs.values()), default=0.0)
    line = (f'Engine check: {len(runs)} runs drawn with seed {check.get("seed")} run again '
            f'through the nodes; {identical} of {len(runs)} identical (recorded ground_truth, '
            f'state_estimate, stern_plane, stern_plane_cmd, depth_setpoint bit for bit and '
            f'every report figure; the command latency is not compared), largest difference '
            f'{worst:.3g}.')
    mismatched = [name for name, r in runs.items() if not r['identical']]
    if mismatched:
        line += ' MISMATCH: ' + '; '.join(
            f'{name}: {", ".join(runs[name]["differences"][:3])}' for name in mismatched)
    return line
