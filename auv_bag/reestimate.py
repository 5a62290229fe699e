"""`auv_bag reestimate`: run an observer of the core over a bag's recorded depth, imu and
stern-plane angle without DDS, exactly as the observer node does in lockstep, write the
estimates into a new bag and report the error against the recorded ground_truth.

The angle is the observer node's `fin_input`: `applied` reads the bag's /stern_plane (the fin's
position sensor), `command` its /stern_plane_cmd (give `-p fin_input:=command`, or the
`fin_input` argument). A bag whose recorded observer parameters have no fin_input was recorded
before the parameter existed, when the observer used the command: `command` there.
Messages are decoded with rclpy.serialization and fed in log_time order to the calls the
node's callbacks make, EstimatorRunner.on_depth / on_imu / on_fin / on_command with
wait_for_command=True (a repeated depth stamp republishes the latest estimate), so the
re-estimate runs the live observer's input handling itself, plausibility checks included. The
receiver's clock those calls take is what the live node's clock read: in a bag with /clock (a
lockstep run; the node ran on sim time) the newest /clock recorded before the message, 0
before the first one, as rclpy's sim time; otherwise the message's log time (when the recorder
received it), with the future-stamp tolerance of the matching mode.
Defaults come from the observer node's parameters as the bag's /parameter_events recorded them
(observer, vehicle_profile, fin_input, publish_rate, initialize_from_measurement,
initial_estimate and the observer's own `<observer>.<name>` values), then from the node's
declared defaults."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import parameter_value_to_python
from rosgraph_msgs.msg import Clock
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState

from auv_bag.bagfile import BagError, BagWriter, check_output
from auv_bag.definitions import DefinitionError
from auv_bag.metadata import qos_to_dict
from auv_bag.player import CLOCK_TOPIC, BagData, read_bag
from auv_model import metrics
from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue, validate_values
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.profiles import ProfileError, load_profile
from auv_observer_node.parameters import OBSERVER_NODE_PARAMETERS
from auv_observer_node.observers import OBSERVERS, ObserverConfigError, make_observer
from auv_observer_node.runner import (APPLIED, COMMAND, EstimatorRunner, check_fin_input,
                                      initial_estimate)
from auv_ros.messages import (SUITE_QOS, odometry_to_state, quaternion_to_pitch, stamp_to_ns,
                              state_to_odometry)

STATES = ('depth', 'pitch', 'heave_velocity', 'pitch_rate')
NODE_DEFAULTS = {spec.name: spec.default for spec in OBSERVER_NODE_PARAMETERS}
DEFAULT_TOPIC = 'state_estimate_reestimated'


@dataclass
class Reestimate:
    output: Path
    topic: str
    observer: str
    parameters: dict[str, ParamValue]
    vehicle_profile: str
    profile_source: str
    fin_input: str = APPLIED
    estimates: dict[int, tuple] = field(default_factory=dict)   # stamp -> [z, theta, w, q]
    truth: dict[int, tuple] = field(default_factory=dict)
    recorded: dict[int, tuple] = field(default_factory=dict)    # the bag's state_estimate
    counters: dict[str, int] = field(default_factory=dict)
    written: int = 0

    def rms(self) -> dict[str, float]:
        """RMS of ground_truth - estimate per state, at the stamps both have."""
        common = sorted(set(self.truth) & set(self.estimates))
        if not common:
            return {}
        error = np.array([np.subtract(self.truth[s], self.estimates[s]) for s in common])
        return {state: metrics.rms(error[:, i]) for i, state in enumerate(STATES)}

    def max_difference_to_recorded(self) -> float | None:
        common = set(self.recorded) & set(self.estimates)
        if not common:
            return None
        return max(float(np.max(np.abs(np.subtract(self.recorded[s], self.estimates[s]))))
                   for s in common)

    def report(self) -> str:
        params = ', '.join(f'{k}={v}' for k, v in sorted(self.parameters.items()))
        lines = [f'observer {self.observer} ({params}) on vehicle profile '
                 f'{self.vehicle_profile} ({self.profile_source}), fin input {self.fin_input}',
                 f'wrote {self.written} estimates on {self.topic} into {self.output}']
        rms = self.rms()
        if rms:
            matched = len(set(self.truth) & set(self.estimates))
            lines.append(f'estimation error RMS vs ground_truth ({matched} stamps matched):')
            lines += [f'  {name:<15} {value:.6e}' for name, value in rms.items()]
        else:
            lines.append('no ground_truth stamp matches an estimate: no RMS')
        difference = self.max_difference_to_recorded()
        if difference is not None:
            lines.append(f'max |reestimated - recorded state_estimate|: {difference:.3e}')
        if self.counters:
            lines.append(f'counters: {self.counters}')
        return '\n'.join(lines)


def parse_assignments(items: list[str] | None) -> dict[str, ParamValue]:
    """['name:=value', ...] with YAML values, as `-p` parses them."""
    values = {}
    for item in items or []:
        name, sep, text = item.partition(':=')
        if not sep or not name:
            raise BagError(f'parameter {item!r}: expected name:=value')
        try:
            values[name] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise BagError(f'parameter {item!r}: {exc}') from exc
    return values


def recorded_parameters(bag: BagData, node: str) -> dict[str, ParamValue]:
    """The last value of each parameter of `node` (e.g. '/auv_observer') in /parameter_events."""
    values: dict[str, ParamValue] = {}
    node = '/' + node.lstrip('/')
    for message in bag.messages:
        if message.topic.rstrip('/').split('/')[-1] != 'parameter_events':
            continue
        event = deserialize_message(message.data, ParameterEvent)
        if event.node != node:
            continue
        for parameter in [*event.new_parameters, *event.changed_parameters]:
            values[parameter.name] = parameter_value_to_python(parameter.value)
        for parameter in event.deleted_parameters:
            values.pop(parameter.name, None)
    return values


def _topic(namespace: str, name: str) -> str:
    """`name` in `namespace` ('' is the root); an absolute name stays as it is."""
    return name if name.startswith('/') else f'{namespace.rstrip("/")}/{name}'


def reestimate(bag_path: str | Path, observer: str | None = None,
               parameters: dict[str, ParamValue] | None = None, output: str | Path | None = None,
               topic: str = DEFAULT_TOPIC, vehicle_profile: str | None = None,
               namespace: str = '', observer_node: str = '/auv_observer',
               wait_for_command: bool = True, fin_input: str | None = None) -> Reestimate:
    """Re-run an observer over a bag; see the module docstring. `fin_input` (APPLIED or
    COMMAND) overrides the recorded one, as `parameters={'fin_input': ...}` does."""
    bag_path = Path(bag_path)
    base = bag_path.with_suffix('') if bag_path.is_file() else bag_path
    out = check_output(Path(output) if output else base.with_name(f'{base.name}_reestimated'))
    bag = read_bag(bag_path)
    recorded = recorded_parameters(bag, observer_node)
    given = dict(parameters or {})
    node_values = {name: recorded.get(name, NODE_DEFAULTS[name]) for name in NODE_DEFAULTS}
    if recorded and 'fin_input' not in recorded:
        node_values['fin_input'] = COMMAND     # recorded before fin_input existed
    for name in list(given):
        if name in NODE_DEFAULTS:
            node_values[name] = given.pop(name)
    if fin_input is not None:
        node_values['fin_input'] = fin_input
    name = observer or str(node_values['observer'])
    if name not in OBSERVERS:
        raise BagError(f'unknown observer {name!r}; valid: {sorted(OBSERVERS)}')
    observer_values = {k[len(name) + 1:]: v for k, v in recorded.items()
                       if k.startswith(f'{name}.')}
    observer_values.update({k.split('.', 1)[1] if k.startswith(f'{name}.') else k: v
                            for k, v in given.items()})
    try:
        observer_values = validate_values(OBSERVERS[name].parameters, observer_values, name)
    except ValueError as exc:
        raise BagError(str(exc)) from exc
    if vehicle_profile:
        profile, source = vehicle_profile, '--vehicle-profile'
    elif 'vehicle_profile' in recorded:
        profile, source = str(recorded['vehicle_profile']), \
            f'{observer_node} vehicle_profile in /parameter_events'
    else:
        profile, source = str(NODE_DEFAULTS['vehicle_profile']), \
            'default: no observer parameters recorded'
    period = 1.0 / float(node_values['publish_rate'])
    try:
        fin = check_fin_input(node_values['fin_input'])
        vehicle = load_profile(profile)
        runner = EstimatorRunner(
            make_observer(name, DivingPlaneModel.from_profile(vehicle), period,
                          observer_values),
            plausible_range(vehicle),
            initial_estimate(bool(node_values['initialize_from_measurement']),
                             list(node_values['initial_estimate'])),
            future_tolerance_ns(CLOCK_TOPIC in bag.topics, period), fin)
    except (ProfileError, ObserverConfigError) as exc:
        raise BagError(str(exc)) from exc
    result = Reestimate(out, _topic(namespace, topic), name, observer_values, profile, source,
                        fin)
    _run(bag, runner, result, namespace, wait_for_command)
    result.counters = dict(runner.counters)
    return result


def _run(bag: BagData, runner: EstimatorRunner, result: Reestimate, namespace: str,
         wait_for_command: bool) -> None:
    depth, imu = _topic(namespace, 'depth'), _topic(namespace, 'imu')
    command, truth = _topic(namespace, 'stern_plane_cmd'), \
        _topic(namespace, 'ground_truth')
    fin = _topic(namespace, 'stern_plane')
    estimate_topic = _topic(namespace, 'state_estimate')
    if depth not in bag.topics:
        raise BagError(f'the bag has no {depth} topic to estimate from')
    angle = fin if runner.fin_input == APPLIED else command
    if angle not in bag.topics:
        raise BagError(f'the bag has no {angle} topic for fin_input {runner.fin_input}'
                       + (' (a bag without the fin sensor: -p fin_input:=command)'
                          if runner.fin_input == APPLIED else ''))
    writer = BagWriter(result.output)
    try:
        copied = set()
        for bag_topic in bag.topics.values():
            try:
                writer.add_topic(bag_topic.name, bag_topic.type, bag_topic.qos_profiles)
                copied.add(bag_topic.name)
            except DefinitionError:
                pass                           # a type without an installed definition
        writer.add_topic(result.topic, 'nav_msgs/msg/Odometry', [qos_to_dict(SUITE_QOS)])

        def publish(log_time: int, stamp: int, estimate) -> None:
            writer.write(result.topic, serialize_message(state_to_odometry(estimate, stamp)),
                         log_time, stamp)
            result.estimates.setdefault(stamp, tuple(float(v) for v in estimate))
            result.written += 1

        sim_time = CLOCK_TOPIC in bag.topics
        clock_ns = 0                           # rclpy's sim time before the first /clock
        for message in bag.messages:
            if message.topic in copied:
                writer.write(message.topic, message.data, message.log_time,
                             message.publish_time)
            if message.topic == CLOCK_TOPIC:
                clock_ns = stamp_to_ns(deserialize_message(message.data, Clock).clock)
                continue
            now = clock_ns if sim_time else message.log_time
            if message.topic == truth:
                msg = deserialize_message(message.data, Odometry)
                result.truth.setdefault(stamp_to_ns(msg.header.stamp), odometry_to_state(msg))
                continue
            if message.topic == estimate_topic:
                msg = deserialize_message(message.data, Odometry)
                result.recorded.setdefault(stamp_to_ns(msg.header.stamp),
                                           odometry_to_state(msg))
                continue
            if message.topic == depth:
                msg = deserialize_message(message.data, PointStamped)
                outcome = runner.on_depth(stamp_to_ns(msg.header.stamp), msg.point.z, now,
                                          wait_for_command)
            elif message.topic == imu:
                msg = deserialize_message(message.data, Imu)
                q = msg.orientation
                outcome = runner.on_imu(stamp_to_ns(msg.header.stamp), quaternion_to_pitch(q),
                                        msg.angular_velocity.y, now, wait_for_command,
                                        orientation=(q.x, q.y, q.z, q.w))
            elif message.topic == angle:       # what the live node subscribed
                msg = deserialize_message(message.data, JointState)
                handle = runner.on_fin if angle == fin else runner.on_command
                outcome = handle(stamp_to_ns(msg.header.stamp), msg.name, msg.position, now,
                                 wait_for_command)
            else:
                continue
            for stamp, estimate in outcome.estimates:
                publish(message.log_time, stamp, estimate)
            if outcome.estimates:              # as ObserverNode._publish
                runner.prepare_next()
    finally:
        writer.close()
