"""`auv_bag analyze`: which controller and observer ran (and when they switched), and the step,
effort, cost, estimation, latency and health metrics of each recorded run."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rclpy.parameter import parameter_value_to_python
from rclpy.serialization import deserialize_message

from auv_bag.bag_info import mcap_files
from auv_bag.definitions import message_class
from auv_bag.scan import ScanResult, iter_messages
from auv_model import metrics
from auv_ros.messages import odometry_to_state, stamp_to_ns, status_node

STATES = ('z', 'theta', 'w', 'q')
PARAMETERS = {('auv_controller', 'controller'), ('auv_observer', 'observer'),
              ('auv_sim', 'stern_plane_limit'), ('auv_controller', 'depth_setpoint'),
              ('auv_sim', 'vehicle_profile'), ('auv_controller', 'vehicle_profile')}
UNKNOWN = 'unknown'


@dataclass
class Signal:
    """Samples by header stamp: t in s (sorted), values one row per stamp."""

    t: np.ndarray
    values: np.ndarray

    @classmethod
    def build(cls, samples: dict[int, tuple], width: int) -> 'Signal':
        stamps = sorted(samples)
        values = np.array([samples[s] for s in stamps], dtype=float).reshape(-1, width)
        return cls(np.array(stamps, dtype=float) * 1e-9, values)

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class ParameterChange:
    node: str
    name: str
    value: object
    time: float              # s, the event's stamp
    initial: bool            # a declaration (new_parameters) rather than a change


@dataclass
class BagData:
    """What analyze needs from one bag, decoded."""

    path: Path
    truth: Signal
    estimate: Signal
    fin: Signal
    command: Signal
    setpoint: Signal
    parameters: list[ParameterChange] = field(default_factory=list)
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)
    command_latency_ns: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


TOPICS = {'ground_truth': 'truth', 'state_estimate': 'estimate', 'stern_plane': 'fin',
          'stern_plane_cmd': 'command', 'depth_setpoint': 'setpoint'}


class Decoder:
    """Builds a BagData from decoded messages, one `add` per message in log-time order: what
    load_bag does with a bag's messages, and auv_bag.core_engine with the few message objects
    (parameter events, diagnostics) of a run it analyses from its arrays."""

    def __init__(self, path: str | Path) -> None:
        self.samples: dict[str, dict[int, tuple]] = {k: {} for k in TOPICS.values()}
        self.data = BagData(Path(path), *(Signal(np.zeros(0), np.zeros((0, 1)))
                                          for _ in range(5)))

    @staticmethod
    def wanted(topic: str) -> bool:
        """Whether analyze uses the messages of `topic`."""
        return (topic.rsplit('/', 1)[-1] in TOPICS
                or topic in ('/parameter_events', '/diagnostics'))

    def add(self, topic: str, msg, log_time: int) -> None:
        """One decoded message of `topic` received at `log_time` (ns)."""
        data, samples = self.data, self.samples
        key = TOPICS.get(topic.rsplit('/', 1)[-1])
        if key in ('truth', 'estimate'):
            samples[key].setdefault(stamp_to_ns(msg.header.stamp), odometry_to_state(msg))
        elif key in ('fin', 'command'):
            stamp = stamp_to_ns(msg.header.stamp)
            value = float(msg.position[0]) if len(msg.position) else math.nan
            if key == 'command' and stamp not in samples[key]:
                data.command_latency_ns.append(log_time - stamp)
            samples[key].setdefault(stamp, (value,))
        elif key == 'setpoint':
            samples[key].setdefault(stamp_to_ns(msg.header.stamp), (msg.point.z,))
        elif topic == '/parameter_events':
            _parameter_event(data, msg)
        elif topic == '/diagnostics':
            for status in msg.status:
                name = status_node(status.name)
                data.diagnostics[name] = {kv.key: kv.value for kv in status.values}

    def finish(self, samples: dict[str, dict[int, tuple]] | None = None) -> BagData:
        """The BagData, its signals from the decoded samples, or from `samples` ({signal:
        {stamp ns: row}}, the first row of a repeated stamp, as decoding keeps it) where
        given."""
        given = {**self.samples, **(samples or {})}
        data = self.data
        for key, width in (('truth', 4), ('estimate', 4), ('fin', 1), ('command', 1),
                           ('setpoint', 1)):
            setattr(data, key, Signal.build(given[key], width))
        return data


def load_bag(path: str | Path) -> BagData:
    """Decode the topics analyze uses from every .mcap file of a bag (salvaging, as info)."""
    decoder = Decoder(path)
    classes: dict[str, type] = {}
    for file in mcap_files(Path(path)):
        result = ScanResult(file)
        for message in iter_messages(result):   # streamed; a channel precedes its messages
            channel = result.channels.get(message.channel_id)
            if channel is None:
                continue
            schema = result.schemas.get(channel.schema_id)
            if schema is None or not decoder.wanted(channel.topic):
                continue
            if schema.name not in classes:
                classes[schema.name] = message_class(schema.name)
            decoder.add(channel.topic, deserialize_message(message.data, classes[schema.name]),
                        message.log_time)
        decoder.data.notes += [f'{file.name}: {p}' for p in result.problems]
    return decoder.finish()


def _parameter_event(data: BagData, msg) -> None:
    node = msg.node.rsplit('/', 1)[-1]
    for initial, parameters in ((True, msg.new_parameters), (False, msg.changed_parameters)):
        for parameter in parameters:
            if (node, parameter.name) in PARAMETERS:
                change = ParameterChange(node, parameter.name,
                                         parameter_value_to_python(parameter.value),
                                         stamp_to_ns(msg.stamp) * 1e-9, initial)
                if change not in data.parameters:          # one event per publisher seen
                    data.parameters.append(change)


@dataclass
class Analysis:
    """One bag's row: laws in force, switches, metrics (NaN where not measurable)."""

    bag: str
    label: str = ''                  # a display name for plots (default: bag and laws)
    controller: str = UNKNOWN
    observer: str = UNKNOWN
    switches: list[str] = field(default_factory=list)
    reference: str = '0'
    duration: float = math.nan
    settling_time: float = math.nan
    overshoot_percent: float = math.nan
    rise_time: float = math.nan
    steady_state_error: float = math.nan
    iae: float = math.nan
    ise: float = math.nan
    effort: float = math.nan
    peak_stern_plane: float = math.nan
    max_pitch_deg: float = math.nan
    stern_plane_limit: float = 0.0
    time_at_limit: float = math.nan
    cost_j: float = math.nan
    estimate_rms: tuple[float, ...] = (math.nan,) * 4
    latency_ms: tuple[float, float, float] = (math.nan,) * 3
    lockstep_misses: str = 'n/a'
    rejected: str = 'n/a'
    diverged: bool = False
    notes: list[str] = field(default_factory=list)
    data: BagData | None = field(default=None, repr=False)


def _laws(data: BagData, result: Analysis) -> None:
    for node, name, attribute in (('auv_controller', 'controller', 'controller'),
                                  ('auv_observer', 'observer', 'observer')):
        events = sorted((p for p in data.parameters if p.node == node and p.name == name),
                        key=lambda p: p.time)
        if events:
            setattr(result, attribute, str(events[0].value))
            for previous, event in zip(events, events[1:]):
                if event.value != previous.value:
                    result.switches.append(f'{name} {previous.value} -> {event.value} at '
                                           f't = {event.time:.3f} s')
            if not events[0].initial:
                result.notes.append(f'{name}: first seen as a change at t = '
                                    f'{events[0].time:.3f} s (declaration not recorded)')
            continue
        # No parameter event: the node's own /diagnostics say which one runs.
        diagnostics = data.diagnostics.get(node, {})
        value = diagnostics.get('selected' if name == 'controller' else 'observer')
        if value:
            setattr(result, attribute, value)
            result.notes.append(f'{name} from /diagnostics (no parameter event recorded)')
    running = data.diagnostics.get('auv_controller', {}).get('running')
    selected = data.diagnostics.get('auv_controller', {}).get('selected')
    if running and selected and running != selected:
        result.notes.append(f'controller fallback engaged: running {running} instead of '
                            f'{selected}')


def _last_parameter(data: BagData, node: str, name: str):
    values = [p for p in sorted(data.parameters, key=lambda p: p.time)
              if p.node == node and p.name == name]
    return values[-1].value if values else None


def _health(data: BagData, result: Analysis) -> None:
    sim = data.diagnostics.get('auv_sim', {})
    if 'misses' in sim:
        result.lockstep_misses = sim['misses']
    rejected, reported = [], False
    for node, key in (('auv_sim', 'rejected_commands'), ('auv_controller', 'rejected_inputs'),
                      ('auv_observer', 'rejected_inputs')):
        value = data.diagnostics.get(node, {}).get(key)
        if value is not None:
            reported = True
            if value not in ('{}', '0'):
                rejected.append(f'{node.split("_", 1)[1]} {value}')
    if reported:
        result.rejected = '; '.join(rejected) or '0'


def plant_limit(data: BagData) -> float:
    """The fin angle limit the sim applied (rad, 0 = none): its /diagnostics
    `stern_plane_limit` (the plant's, also with `actuator: profile`, where the parameter stays
    0), else the last recorded `stern_plane_limit` parameter, else 0."""
    reported = data.diagnostics.get('auv_sim', {}).get('stern_plane_limit')
    if reported is not None:
        try:
            return float(reported)
        except ValueError:
            pass
    limit = _last_parameter(data, 'auv_sim', 'stern_plane_limit')
    return float(limit) if isinstance(limit, (int, float)) else 0.0


def analyze(path: str | Path) -> Analysis:
    """Decode one bag and compute its row."""
    return analyze_data(load_bag(path))


def analyze_data(data: BagData) -> Analysis:
    """The row of a decoded run (load_bag's, or auv_bag.core_engine's from a core run's
    arrays), named after data.path."""
    result = Analysis(data.path.name, data=data)
    result.notes += data.notes
    _laws(data, result)
    _health(data, result)
    result.stern_plane_limit = plant_limit(data)
    if data.command_latency_ns:
        latency = np.array(data.command_latency_ns, dtype=float) * 1e-6
        if abs(np.median(latency)) > 1e9:
            result.notes.append('command latency not measurable: the recorder stamped receive '
                                'times on another clock (record with --use-sim-time)')
        else:
            p50, p99 = np.percentile(latency, [50, 99])
            result.latency_ms = (float(p50), float(p99), float(latency.max()))
    truth = data.truth
    if len(truth) < 2:
        result.notes.append('fewer than 2 ground_truth samples: no step metrics')
        return result
    t, depth = truth.t, truth.values[:, 0]
    result.duration = float(t[-1] - t[0])
    if len(data.setpoint):
        reference = np.interp(t, data.setpoint.t, data.setpoint.values[:, 0])
        result.reference = 'depth_setpoint topic'
    else:
        constant = _last_parameter(data, 'auv_controller', 'depth_setpoint')
        constant = float(constant) if isinstance(constant, (int, float)) else 0.0
        reference = np.full_like(t, constant)
        result.reference = f'{constant:g} m'
    target = float(reference[-1])
    error = depth - reference
    result.settling_time = metrics.settling_time(t, depth, target)
    result.overshoot_percent = metrics.overshoot_percent(depth, target)
    result.rise_time = metrics.rise_time(t, depth, target)
    result.steady_state_error = metrics.steady_state_error(t, error)
    result.iae = metrics.iae(t, error)
    result.ise = metrics.ise(t, error)
    result.max_pitch_deg = float(np.degrees(np.nanmax(np.abs(truth.values[:, 1]))))
    result.diverged = metrics.diverged(depth, reference)
    lost = data.diagnostics.get('auv_sim', {}).get('vehicle_lost')
    if lost:                          # the sim froze the state at the bound it left
        result.diverged = True
        result.notes.append(f'vehicle lost: {lost}')
    if len(data.fin):
        d = np.interp(t, data.fin.t, data.fin.values[:, 0])
        result.effort = metrics.control_effort(data.fin.t, data.fin.values[:, 0])
        result.peak_stern_plane = metrics.peak_abs(data.fin.values[:, 0])
        result.time_at_limit = metrics.time_at_limit(data.fin.t, data.fin.values[:, 0],
                                                     result.stern_plane_limit)
        deviation = truth.values - np.column_stack([reference, np.zeros((len(t), 3))])
        result.cost_j = metrics.quadratic_cost(t, deviation, d)
    if len(data.estimate):
        common, ti, ei = np.intersect1d(truth.t, data.estimate.t, return_indices=True)
        if common.size:
            diff = truth.values[ti] - data.estimate.values[ei]
            result.estimate_rms = tuple(metrics.rms(diff[:, i]) for i in range(4))
    return result


# --- output -----------------------------------------------------------------------------

COLUMNS = ('bag', 'controller', 'observer', 'settling 2 % (s)', 'overshoot (%)',
           'rise 10-90 (s)', 'ss error (m)', 'IAE (m s)', 'ISE (m^2 s)', 'effort (rad^2 s)',
           'peak |d| (rad)', 'max |pitch| (deg)', 'at limit (s)', 'J (3.28)',
           'est RMS z/theta/w/q', 'latency p50/p99/max (ms)', 'misses', 'rejected', 'status')


def format_number(value: float, digits: int = 3) -> str:
    return 'n/a' if value is None or math.isnan(value) else f'{value:.{digits}g}'


def format_settling(value: float) -> str:
    return 'not settled' if math.isnan(value) else f'{value:.2f}'


def markdown_row(cells) -> str:
    """One Markdown table row, with | in the cells escaped."""
    return '| ' + ' | '.join(str(c).replace('|', '\\|') for c in cells) + ' |'


def status(result: Analysis) -> str:
    if result.diverged:
        return 'DIVERGED'
    if result.data is not None and len(result.data.truth) < 2:
        return 'NO DATA'
    return 'ok'


def row(result: Analysis) -> list[str]:
    n = format_number
    return [result.bag, result.controller, result.observer,
            format_settling(result.settling_time), n(result.overshoot_percent),
            n(result.rise_time), n(result.steady_state_error), n(result.iae), n(result.ise),
            n(result.effort), n(result.peak_stern_plane), n(result.max_pitch_deg),
            n(result.time_at_limit) if result.stern_plane_limit > 0 else 'no limit',
            n(result.cost_j), '/'.join(n(v, 2) for v in result.estimate_rms),
            '/'.join(n(v, 3) for v in result.latency_ms), result.lockstep_misses,
            result.rejected, status(result)]


def text_table(results: list[Analysis]) -> str:
    rows = [list(COLUMNS)] + [row(r) for r in results]
    widths = [max(len(r[i]) for r in rows) for i in range(len(COLUMNS))]
    lines = ['  '.join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    for result in results:
        for item in result.switches + result.notes:
            lines.append(f'{result.bag}: {item}')
    return '\n'.join(lines)


def markdown_table(results: list[Analysis]) -> list[str]:
    return [markdown_row(COLUMNS), '|' + ' --- |' * len(COLUMNS),
            *(markdown_row(row(result)) for result in results)]


def markdown_report(results: list[Analysis]) -> str:
    lines = ['# Bag analysis', ''] + markdown_table(results) + ['']
    for result in results:
        if result.switches or result.notes:
            lines += [f'- `{result.bag}`: ' + '; '.join(result.switches + result.notes)]
    return '\n'.join(lines) + '\n'


CSV_FIELDS = ('bag', 'controller', 'observer', 'reference', 'duration', 'settling_time',
              'overshoot_percent', 'rise_time', 'steady_state_error', 'iae', 'ise', 'effort',
              'peak_stern_plane', 'max_pitch_deg', 'stern_plane_limit', 'time_at_limit',
              'cost_j')


def write_csv(results: list[Analysis], path: str | Path) -> None:
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow([*CSV_FIELDS, *(f'estimate_rms_{s}' for s in STATES),
                         'latency_p50_ms', 'latency_p99_ms', 'latency_max_ms',
                         'lockstep_misses', 'rejected', 'diverged', 'switches', 'notes'])
        for r in results:
            writer.writerow([getattr(r, name) for name in CSV_FIELDS] + list(r.estimate_rms)
                            + list(r.latency_ms) + [r.lockstep_misses, r.rejected, r.diverged,
                                                    '; '.join(r.switches), '; '.join(r.notes)])
