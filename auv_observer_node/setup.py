"""auv_observer's core objects from its parameter values, ROS-free: the vehicle's nominal model,
the observer chosen by `observer` and the EstimatorRunner that feeds it (auv_observer_node.
runner). ObserverNode builds itself from these, and so do auv_tools.core_loop and any loop
that runs the observer's core without a node: the logic exists once.

`values` is a plain dict {parameter name: value} with the names the node declares
(auv_observer_node.parameters.PARAMETER_GROUPS, e.g. 'observer', 'kalman.fin_state'); a name
not given takes its declared default. The values are used as given: a node's ParameterSet (or
auv_tools.core_loop.NodeParameters) has checked each against its ParamSpec. A value the
observer cannot run with is a ValueError with the reason (ObserverConfigError, ProfileError;
the node's ConfigurationError)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from auv_model.model import DivingPlaneModel
from auv_model.params import TRIGGERS, ParamValue, declared_values, group_values
from auv_model.plausibility import future_tolerance_ns, plausible_range
from auv_model.profiles import VehicleProfile, load_profile
from auv_observer_node.observers import NO_OBSERVER, OBSERVERS, StateObserver, make_observer
from auv_observer_node.parameters import PARAMETER_GROUPS
from auv_observer_node.runner import EstimatorRunner, check_fin_input, initial_estimate


def observer_values(values: Mapping[str, object] | None = None) -> dict[str, ParamValue]:
    """Every parameter the observer node declares: its default, or the value in `values`
    (arrays copied)."""
    return declared_values(PARAMETER_GROUPS, values)


def build_observer(name: str, model: DivingPlaneModel, period: float,
                   values: Mapping[str, ParamValue]) -> StateObserver | None:
    """The observer `name` (None for `none`) for the sample `period` (s) with its parameters
    `values` ({short name: value}, defaults where not given); ObserverConfigError."""
    if name == NO_OBSERVER:
        return None
    return make_observer(name, model, period, values)


@dataclass
class ObserverSetup:
    """Everything auv_observer runs on, ROS-free (observer_from_parameters). `observer` is
    None for `observer: none` (the runner then holds none either)."""

    profile: VehicleProfile
    model: DivingPlaneModel        # the nominal model of the profile (thesis eq. 3.2)
    period: float                  # s, 1 / publish_rate: the period observers design for
    lockstep: bool
    event_driven: bool             # estimate each input as it arrives (trigger input, lockstep)
    observer_name: str
    observer: StateObserver | None
    fin_input: str
    runner: EstimatorRunner


def observer_from_parameters(values: Mapping[str, object] | None = None, *,
                             lockstep: bool, check_all: bool = False,
                             profile: VehicleProfile | None = None) -> ObserverSetup:
    """The observer's core objects from its parameter values (module docstring), as
    ObserverNode builds them: the nominal model of `vehicle_profile` (or the already loaded
    `profile`, which must be that one), the observer `observer` designed for 1 / publish_rate
    with its `<observer>.*` parameters, the initial estimate (initialize_from_measurement,
    initial_estimate), `fin_input`, and the EstimatorRunner with the vehicle's plausible
    range and the stamp tolerance of the clock (`lockstep`: the sim's, use_sim_time).
    `check_all` builds every observer with its parameters first, as the node does at start-up
    to refuse an unusable one it could switch to (a batch of runs leaves it off). ValueError
    (ObserverConfigError, ProfileError) with the reason."""
    p = observer_values(values)
    if profile is None:
        profile = load_profile(p['vehicle_profile'])
    model = DivingPlaneModel.from_profile(profile)
    period = 1.0 / p['publish_rate']
    trigger = p['trigger']
    if trigger not in TRIGGERS:
        raise ValueError(f'trigger {trigger!r}: valid are {", ".join(TRIGGERS)}')
    name = p['observer']
    if check_all:
        for other in OBSERVERS:              # every observer's parameters must be usable
            build_observer(other, model, period, group_values(p, f'{other}.'))
    observer = build_observer(name, model, period, group_values(p, f'{name}.'))
    start = initial_estimate(p['initialize_from_measurement'], p['initial_estimate'])
    # Read-only: it says whether the vehicle has a fin position sensor, and it decides what
    # completes a sample; switched at run time, the pending samples (stored under the other
    # rule) and the lockstep wait would change under the estimate.
    fin_input = check_fin_input(p['fin_input'])
    runner = EstimatorRunner(observer, plausible_range(profile), start,
                             future_tolerance_ns(lockstep, period), fin_input)
    return ObserverSetup(profile, model, period, lockstep, lockstep or trigger == 'input', name,
                         observer, fin_input, runner)
