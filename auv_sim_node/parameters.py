"""Every parameter of auv_sim, declared once: the node declares these groups, and
`auv_tools.reference_tables` (the README's tables, config/auv_sim.yaml) and the tests read
them. ROS-free."""

from __future__ import annotations

from auv_model.actuator import ActuatorSpec
from auv_model.params import ParamSpec
from auv_model.process import PROCESS_PARAMETERS
from auv_model.profiles import HYDRODYNAMIC_COEFFICIENTS
from auv_model.sensors import NOISE_PARAMETERS, SENSOR_NOISE
from auv_sim_node.plant import PlantConfig, actuator_fields
from auv_sim_node.watchdog import WATCHDOG_ACTIONS

# Noise and plant-input parameters may change at run time; the rest is fixed at start-up.
PLANT_TUNABLES = ('stern_plane_limit', 'fin_time_constant', 'fin_rate_limit',
                  'input_uncertainty', 'depth_noise_std', 'pitch_noise_std',
                  'pitch_rate_noise_std')
# The plant tunables that make up the fin, and where `actuator` takes them from.
ACTUATOR_TUNABLES = ('stern_plane_limit', 'fin_time_constant', 'fin_rate_limit')
ACTUATOR_MODES = ('ideal', 'profile')
# The sensor noise the sim adds by default (issue 10, section 1): the sensors' of
# auv_model.sensors (NOISE_PARAMETERS, SENSOR_NOISE), the levels docs/observers.md ("Sensor
# noise levels") justifies for a pressure depth sensor and an AHRS of the REMUS class, which
# the `kalman` observer's defaults assume too.
DEFAULT_ACTUATOR = 'profile'            # the vehicle's real fin (issue 10, section 1)
# The thesis's conditions, one parameter set away from the defaults: its ideal actuator and
# noise-free sensors (the thesis campaign, config/thesis_conditions.yaml, `make demo --thesis`
# and every test of the thesis's behaviour pass these explicitly). The ROS-free PlantConfig's
# defaults are these conditions already.
NO_SENSOR_NOISE: dict[str, float] = dict.fromkeys(NOISE_PARAMETERS, 0.0)
THESIS_SIM: dict[str, object] = {'actuator': 'ideal', **NO_SENSOR_NOISE}

SCALE_PARAMETERS = tuple(
    ParamSpec(name, 'double', 1.0, f'factor on {name} of the simulated vehicle only',
              minimum=-10.0, maximum=10.0, read_only=True)
    for name in HYDRODYNAMIC_COEFFICIENTS)

# The plant's defaults (the thesis model the core tests use) are the parameters' defaults,
# except the actuator and the sensor noise above (the thesis's values are THESIS_SIM).
_PLANT = PlantConfig()
SIM_PARAMETERS = (
    ParamSpec('vehicle_profile', 'string', 'remus_thesis',
              'vehicle profile name in config/vehicles (remus_thesis, remus_min_phase) or a '
              'YAML path', read_only=True),
    ParamSpec('initial_state', 'double_array', [1.0, 0.0, 0.0, 0.0],
              'initial [depth m, pitch rad, heave velocity m/s, pitch rate rad/s]',
              read_only=True, length=4),
    ParamSpec('sensor_rate', 'double', 100.0, 'sample rate of every published topic (Hz)',
              minimum=1.0, maximum=2000.0, read_only=True),
    ParamSpec('integration_step', 'double', _PLANT.integration_step,
              'largest RK4 step (s); each sensor period is split into equal steps',
              minimum=1e-5, maximum=0.1, read_only=True),
    ParamSpec('stern_plane_limit', 'double', _PLANT.stern_plane_limit,
              'stern-plane saturation |d| <= limit (rad); 0 = none as in the thesis; '
              'Prestero: 0.2374 (13.6 deg)', minimum=0.0, maximum=1.5708),
    ParamSpec('fin_time_constant', 'double', _PLANT.fin_time_constant,
              'first-order fin lag (s); 0 = none; Fossen\'s REMUS 100: 0.1',
              minimum=0.0, maximum=10.0),
    ParamSpec('fin_rate_limit', 'double', _PLANT.fin_rate_limit,
              'fin rate limit |d\'| <= limit (rad/s), on the lag\'s step; 0 = none',
              minimum=0.0, maximum=100.0),
    ParamSpec('actuator', 'string', DEFAULT_ACTUATOR,
              'the fin the sim applies: profile (the default) = the vehicle profile\'s '
              'actuator section (angle limit, rate limit, lag: the REMUS 100\'s on the shipped '
              'profiles), refused for a profile without one (set actuator: ideal for it); '
              'with profile stern_plane_limit, fin_time_constant and fin_rate_limit must stay '
              '0 (a non-zero one is refused, at start-up and at run time); ideal = those three '
              'as given (all 0: the thesis\'s ideal fin)', read_only=True),
    ParamSpec('input_uncertainty', 'double', _PLANT.input_uncertainty,
              'amplitude (rad) of a uniform random input added to the command, redrawn each '
              'sensor period (thesis 4.5.2 uses 0.1)', minimum=0.0, maximum=1.0),
    ParamSpec('depth_noise_std', 'double', SENSOR_NOISE['depth_noise_std'],
              'depth sensor noise standard deviation (m); default: a pressure sensor of a '
              '100 m rated vehicle (docs/observers.md, "Sensor noise levels"); 0 = none as in '
              'the thesis', minimum=0.0, maximum=10.0),
    ParamSpec('pitch_noise_std', 'double', SENSOR_NOISE['pitch_noise_std'],
              'pitch noise standard deviation (rad); default: an AHRS\'s 0.2 deg RMS; 0 = '
              'none as in the thesis', minimum=0.0, maximum=1.0),
    ParamSpec('pitch_rate_noise_std', 'double', SENSOR_NOISE['pitch_rate_noise_std'],
              'pitch-rate noise standard deviation (rad/s); default: a MEMS gyro\'s noise '
              'density over the 50 Hz band of 100 Hz samples; 0 = none as in the thesis',
              minimum=0.0, maximum=1.0),
    ParamSpec('seed', 'integer', _PLANT.seed,
              'seed of the noise and input-uncertainty generators (the same seed gives the '
              'same run in lockstep)',
              minimum=0, maximum=2 ** 31 - 1, read_only=True),
    ParamSpec('parameter_uncertainty_percent', 'double', 0.0,
              'draw every hydrodynamic coefficient of the simulated vehicle within +-X % of '
              'its (scaled) value, from seed; the observer and controller keep the nominal '
              'model', minimum=0.0, maximum=90.0, read_only=True),
    ParamSpec('lockstep', 'bool', False,
              'publish /clock and advance only when the command for the current sample '
              'arrived (run the other nodes with use_sim_time:=true)', read_only=True),
    ParamSpec('lockstep_timeout', 'double', 1.0,
              'wall time (s) to wait for a command in lockstep before holding the last one '
              'and counting a miss', minimum=0.001, maximum=3600.0),
    ParamSpec('lockstep_min_subscribers', 'integer', 0,
              'lockstep: stay at t = 0 until ground_truth has at least this many subscribers '
              '(so a recorder or monitor sees the whole run)', minimum=0, maximum=100,
              read_only=True),
    ParamSpec('lockstep_start_delay', 'double', 0.0,
              'lockstep: once the loop has closed at t = 0, keep re-sending the first sample '
              'for this many wall seconds before advancing, so that late DDS matches (a '
              'recorder\'s subscription to the commands) complete first', minimum=0.0,
              maximum=60.0, read_only=True),
    ParamSpec('end_time', 'double', 0.0,
              'vehicle time (s) at which the simulation stops advancing; 0 = never',
              minimum=0.0, maximum=1e9, read_only=True),
    ParamSpec('command_timeout', 'double', 0.2,
              'real time: after this many seconds without a valid stern_plane_cmd the fin takes '
              'command_timeout_action until commands return; 0 = off (armed by the first '
              'command; lockstep has lockstep_timeout instead)', minimum=0.0, maximum=3600.0),
    ParamSpec('command_timeout_action', 'string', 'neutral',
              f'what the fin does on a command timeout: {" or ".join(WATCHDOG_ACTIONS)} '
              '(neutral = 0 rad, hold = the last valid command)'),
    ParamSpec('command_source', 'string', '',
              'apply stern_plane_cmd only from this node (name relative to the sim\'s '
              'namespace, or absolute); \'\' = any. Judged from the graph: while another '
              'node publishes on the topic no command is applied', read_only=True),
)


def actuator_refusal(mode: str, profile_name: str, actuator: ActuatorSpec,
                     explicit: dict[str, float]) -> str | None:
    """Why `actuator: <mode>` cannot run with this profile's actuator and the explicit fin
    parameters (ACTUATOR_TUNABLES: name -> value); None when it can. 'profile' needs an
    actuator section and all three explicit values 0 (the profile's and an explicit value are
    never mixed: which one acts would be a guess)."""
    if mode not in ACTUATOR_MODES:
        return f'actuator = {mode!r}: must be {" or ".join(ACTUATOR_MODES)}'
    if mode == 'ideal':
        return None
    if actuator.ideal:
        return (f'actuator = \'profile\': vehicle profile {profile_name} has no actuator '
                'section (its fin is the thesis\'s ideal one); add one or use actuator = '
                '\'ideal\' with explicit stern_plane_limit, fin_time_constant, fin_rate_limit')
    given = {name: value for name, value in explicit.items() if value != 0.0}
    if given:
        listed = ', '.join(f'{name} = {value:g}' for name, value in given.items())
        return (f'actuator = \'profile\' and {listed}: the profile {profile_name} states the '
                f'fin ({actuator_summary(actuator)}); give either actuator = \'profile\' with '
                'these at 0, or actuator = \'ideal\' with explicit values')
    return None


def actuator_summary(actuator: ActuatorSpec) -> str:
    """'angle limit 0.2374 rad, rate limit 0.5 rad/s, lag 0.1 s' (from the plant's fields)."""
    fields = actuator_fields(actuator)
    return (f'angle limit {fields["stern_plane_limit"]:g} rad, rate limit '
            f'{fields["fin_rate_limit"]:g} rad/s, lag {fields["fin_time_constant"]:g} s')


# (prefix, specs): the node declares `prefix + spec.name` for each.
PARAMETER_GROUPS: tuple[tuple[str, tuple[ParamSpec, ...]], ...] = (
    ('', SIM_PARAMETERS + PROCESS_PARAMETERS),
    ('parameter_scale.', SCALE_PARAMETERS),
)
