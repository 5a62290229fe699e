"""Every parameter of auv_observer, declared once: the node's own and each observer's (from
the registry). The node declares these groups, and `auv_tools.reference_tables` (the README's
tables, config/auv_observer.yaml), `auv_bag reestimate` and the tests read them. ROS-free."""

from __future__ import annotations

from auv_model.params import ParamSpec
from auv_model.process import PROCESS_PARAMETERS
from auv_observer_node.observers import NO_OBSERVER, OBSERVERS, hgo_full, hgo_reduced
from auv_observer_node.runner import APPLIED, FIN_INPUTS

# The thesis's observers where the defaults are the vehicle's (issue 10;
# config/thesis_conditions.yaml, with the sim's THESIS_SIM): the high-gain parameters where the
# default eps is designed from the sensor noise, and the Luenberger observer from depth alone
# (thesis 3.21) where it measures pitch and pitch rate too by default.
THESIS_OBSERVER: dict[str, object] = {'hgo_reduced.eps': hgo_reduced.THESIS_EPS,
                                      'hgo_full.eps': hgo_full.THESIS_EPS,
                                      'luenberger.use_imu': False}

OBSERVER_NODE_PARAMETERS = (
    # kalman by default: the sim's sensors are noisy by default (issue 10), and under that noise
    # luenberger makes the default lqr chatter the fin at its limit at rest (docs/bad_input.md
    # section 6); the thesis campaign names its observers.
    ParamSpec('observer', 'string', 'kalman',
              f'state observer: one of {sorted([*OBSERVERS, NO_OBSERVER])} (none publishes '
              'nothing; remap the controller to ground_truth: at run time none is refused '
              'while a node subscribes to state_estimate)'),
    ParamSpec('vehicle_profile', 'string', 'remus_thesis',
              'nominal vehicle model the observer uses (name or YAML path)', read_only=True),
    ParamSpec('trigger', 'string', 'input',
              'input: estimate each sample as it arrives (the sensor rate; lowest latency; '
              'always so with use_sim_time); timer: publish the latest estimate at '
              'publish_rate', read_only=True),
    ParamSpec('fin_input', 'string', APPLIED,
              f'the stern-plane angle the observer propagates with, one of {list(FIN_INPUTS)}: '
              'applied = the fin position sensor (topic stern_plane, stamped at the end of the '
              'interval it was held over; a sample waits for it, never for the controller), '
              'command = stern_plane_cmd held (a vehicle without a fin sensor; blind to '
              'saturation, lag and input uncertainty)', read_only=True),
    ParamSpec('publish_rate', 'double', 100.0,
              'estimate rate (Hz) with trigger timer; also the rate the discretisation is '
              'checked at', minimum=1.0, maximum=2000.0, read_only=True),
    ParamSpec('initialize_from_measurement', 'bool', True,
              'start from the first depth measurement (other states 0); false: initial_estimate'),
    ParamSpec('initial_estimate', 'double_array', [0.0, 0.0, 0.0, 0.0],
              'initial [depth, pitch, heave velocity, pitch rate] when not initialised from '
              'the measurement', length=4),
)

# (prefix, specs): the node declares `prefix + spec.name` for each.
PARAMETER_GROUPS: tuple[tuple[str, tuple[ParamSpec, ...]], ...] = (
    ('', OBSERVER_NODE_PARAMETERS + PROCESS_PARAMETERS),
    *((f'{name}.', observer.parameters) for name, observer in OBSERVERS.items()),
)
