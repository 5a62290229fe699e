"""Every parameter of auv_controller, declared once: the node's own, the envelope's, the
reference generator's and each law's (from the registry). The node declares these groups, and
`auv_tools.reference_tables` (the README's tables, config/auv_controller.yaml) and the tests
read them. ROS-free."""

from __future__ import annotations

import math

from auv_controller_node.laws import LAWS
from auv_controller_node.supervisor import ACTUATOR_MODES, FRESH_SAMPLES, Envelope
from auv_model.params import ParamSpec
from auv_model.process import PROCESS_PARAMETERS
from auv_model.reference import ACCELERATION_SHARE, REFERENCE_TYPES, ReferenceSpec

# m; the range of every depth parameter. The vehicle profile's rated depth (max_depth, REMUS
# 100: 100 m) is the tighter bound the node checks them and every depth setpoint against.
DEPTH_LIMIT = 10_000.0
MAX_WAYPOINTS = 1000
DEFAULT_ACTUATOR = 'profile'            # the vehicle's real fin (issue 10, section 1)
# The thesis's conditions for the controller: its laws designed for the ideal fin, commands
# unbounded (with the sim's THESIS_SIM: the thesis campaign, config/thesis_conditions.yaml).
THESIS_CONTROLLER: dict[str, object] = {'actuator': 'ideal'}

_ENVELOPE = Envelope()        # the envelope's defaults are the parameters' defaults
CONTROLLER_NODE_PARAMETERS = (
    ParamSpec('controller', 'string', 'lqr', f'control law: one of {sorted(LAWS)}'),
    ParamSpec('vehicle_profile', 'string', 'remus_thesis',
              'nominal vehicle model the gains are designed on (name or YAML path)',
              read_only=True),
    # The vehicle's real fin by default, as the sim's `actuator` (issue 10, section 1); the
    # thesis's ideal fin is THESIS_CONTROLLER.
    ParamSpec('actuator', 'string', DEFAULT_ACTUATOR,
              f'the fin the laws design for and every command is bounded by: one of '
              f'{list(ACTUATOR_MODES)}, as the sim\'s actuator parameter; profile (the '
              'default) = the vehicle profile\'s actuator section (angle limit, rate limit, '
              'lag), refused for a profile without one (set actuator: ideal for it); ideal = '
              'the thesis\'s unlimited, instantaneous fin (no bound; an infinite recoverable '
              'region)', read_only=True),
    ParamSpec('trigger', 'string', 'input',
              'input: answer each new state estimate at once (lowest latency; always so with '
              'use_sim_time); timer: compute from the latest estimate at control_rate',
              read_only=True),
    ParamSpec('control_rate', 'double', 100.0,
              'command rate (Hz) with trigger timer; the period staleness is counted in',
              minimum=1.0, maximum=2000.0, read_only=True),
    # 15 periods (150 ms at 100 Hz) stays inside the LQR + Luenberger loop's delay margin of
    # 181 ms (benchmarks/README.md, "Real time under load"): an estimate younger than that is
    # still better than neutral on the open-loop-unstable vehicle. 5 (50 ms) went neutral
    # on a loaded machine while the law would have held the vehicle.
    ParamSpec('stale_periods', 'integer', 15,
              'go neutral when the state estimate is older than this many control periods',
              minimum=1, maximum=100000),
    ParamSpec('fresh_samples', 'integer', FRESH_SAMPLES,
              'after going neutral on a stale estimate, resume the law only after this many '
              'consecutive fresh estimates (hysteresis: a loaded machine does not flap)',
              minimum=1, maximum=1000),
    ParamSpec('depth_setpoint', 'double', 0.0,
              'commanded depth (m, positive down) until a depth_setpoint message arrives; '
              'within the vehicle profile max_depth', minimum=-DEPTH_LIMIT, maximum=DEPTH_LIMIT),
    ParamSpec('allow_unstable_zero_dynamics', 'bool', False,
              'engage a law that cancels the zero dynamics even when they are unstable (for '
              'study: the pitch diverges)'),
    ParamSpec('fallback_controller', 'string', 'lqr',
              'law that takes over when the running law leaves the envelope'),
    ParamSpec('diagnostics_period', 'double', 1.0,
              'period (s, node clock) of the /diagnostics status', minimum=0.01,
              maximum=3600.0, read_only=True),
)
ENVELOPE_PARAMETERS = (
    ParamSpec('max_pitch', 'double', _ENVELOPE.max_pitch,
              'switch to the fallback law when |pitch| exceeds this (rad; 60 deg)',
              minimum=0.01, maximum=math.pi),
    ParamSpec('min_cos_pitch', 'double', _ENVELOPE.min_cos_pitch,
              'switch to the fallback when |cos(pitch)| drops below this under a law that '
              'divides by cos(pitch)', minimum=0.0, maximum=1.0),
    ParamSpec('min_recoverable_margin', 'double', _ENVELOPE.min_recoverable_margin,
              'below this recoverable margin of the open-loop unstable mode (1 at rest, 0 '
              'where the fin can no longer reverse it) command the recovering fin instead of '
              'the law; in [0, 1), 0 disables; no effect with the ideal actuator',
              minimum=0.0, maximum=1.0),
    ParamSpec('release_recoverable_margin', 'double', _ENVELOPE.release_recoverable_margin,
              'the law commands again once the recoverable margin is above this (hysteresis): '
              'above min_recoverable_margin, at most 1', minimum=0.0, maximum=1.0),
    ParamSpec('recoverable_sigmas', 'double', _ENVELOPE.recoverable_sigmas,
              'the margin the envelope compares is lowered by this many standard deviations '
              'of the estimate\'s error along the unstable mode (from the covariance the '
              'observer publishes), at most 0.3; 0: the estimate\'s margin as it is',
              minimum=0.0, maximum=10.0),
)
_DEFAULT_SPEC = ReferenceSpec()
REFERENCE_PARAMETERS = (
    ParamSpec('type', 'string', _DEFAULT_SPEC.kind,
              f'depth reference: one of {list(REFERENCE_TYPES)}; setpoint = the '
              'depth_setpoint topic, the others are generated here and published on it'),
    ParamSpec('depth', 'double', _DEFAULT_SPEC.depth,
              'constant depth; start depth of step, ramp and feasible; mean of the sine (m); '
              'with the sine amplitude within the vehicle profile max_depth',
              minimum=-DEPTH_LIMIT, maximum=DEPTH_LIMIT),
    ParamSpec('target_depth', 'double', _DEFAULT_SPEC.target_depth,
              'final depth of step, ramp and feasible (m); within the vehicle profile '
              'max_depth', minimum=-DEPTH_LIMIT, maximum=DEPTH_LIMIT),
    ParamSpec('start_time', 'double', _DEFAULT_SPEC.start_time,
              'time of the step (also feasible), start of the ramp and of the waypoints (s '
              'since the first state estimate)', minimum=0.0, maximum=1e9),
    ParamSpec('rate', 'double', _DEFAULT_SPEC.rate, 'ramp rate (m/s)', minimum=1e-6,
              maximum=100.0),
    ParamSpec('amplitude', 'double', _DEFAULT_SPEC.amplitude, 'sine amplitude (m)',
              minimum=0.0, maximum=DEPTH_LIMIT),
    ParamSpec('period', 'double', _DEFAULT_SPEC.period, 'sine period (s)', minimum=1e-3,
              maximum=1e9),
    ParamSpec('waypoints', 'double_array', [0.0],
              'waypoint depths (m), visited in order; each within the vehicle profile max_depth',
              minimum=-DEPTH_LIMIT, maximum=DEPTH_LIMIT, max_length=MAX_WAYPOINTS),
    ParamSpec('dwell', 'double', _DEFAULT_SPEC.dwell, 'hold at each waypoint (s)',
              minimum=0.0, maximum=1e9),
    ParamSpec('max_rate', 'double', _DEFAULT_SPEC.max_rate,
              'rate limit of the waypoint transitions (m/s)', minimum=1e-6, maximum=100.0),
    ParamSpec('max_pitch', 'double', _DEFAULT_SPEC.max_pitch,
              'feasible: the path pitch (rad; 30 deg as MSS\'s REMUS 100 autopilot) that '
              'bounds the depth rate to speed sin(max_pitch)', minimum=0.01, maximum=1.5),
    ParamSpec('speed', 'double', _DEFAULT_SPEC.speed,
              'feasible: surge speed (m/s) of that rate bound; 0 = the nominal profile\'s u',
              minimum=0.0, maximum=100.0),
    ParamSpec('max_acceleration', 'double', _DEFAULT_SPEC.max_acceleration,
              f'feasible: peak depth acceleration (m/s^2); 0 = {ACCELERATION_SHARE:g} x what '
              'the nominal profile\'s fin holds at its angle limit (refused with an ideal '
              'actuator)',
              minimum=0.0, maximum=100.0),
)

# (prefix, specs): the node declares `prefix + spec.name` for each.
PARAMETER_GROUPS: tuple[tuple[str, tuple[ParamSpec, ...]], ...] = (
    ('', CONTROLLER_NODE_PARAMETERS + PROCESS_PARAMETERS),
    ('envelope.', ENVELOPE_PARAMETERS),
    ('reference.', REFERENCE_PARAMETERS),
    *((f'{name}.', law.parameters) for name, law in LAWS.items()),
)
