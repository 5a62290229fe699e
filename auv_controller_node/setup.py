"""auv_controller's core objects from its parameter values, ROS-free: the nominal model with the
actuator the laws design for, the law and the fallback (auv_controller_node.laws, under the
minimum-phase guard), the envelope, the generated reference (thesis 4.7) and the
ControllerSupervisor that runs them (auv_controller_node.supervisor). ControllerNode builds
itself from these, and so do auv_tools.core_loop and any loop that runs the controller's core
without a node: the logic exists once.

`values` is a plain dict {parameter name: value} with the names the node declares
(auv_controller_node.parameters.PARAMETER_GROUPS, e.g. 'controller', 'lqr.q_diagonal',
'envelope.max_pitch', 'reference.type'); a name not given takes its declared default. The
values are used as given: a node's ParameterSet (or auv_tools.core_loop.NodeParameters) has
checked each against its ParamSpec. A value the controller cannot run with is a ValueError
with the reason (LawConfigError, ProfileError; the node's ConfigurationError)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from auv_controller_node.laws import LAWS, ControlLaw, LawConfigError, make_law
from auv_controller_node.parameters import PARAMETER_GROUPS
from auv_controller_node.supervisor import (ControllerSupervisor, Envelope, controller_actuator,
                                            depth_refusal, guard_refusal, reference_refusal,
                                            with_actuator)
from auv_model.model import DivingPlaneModel
from auv_model.params import TRIGGERS, ParamValue, declared_values, group_values
from auv_model.plausibility import PlausibleRange, future_tolerance_ns, plausible_range
from auv_model.profiles import VehicleProfile, load_profile
from auv_model.reference import ReferenceSpec


def controller_values(values: Mapping[str, object] | None = None) -> dict[str, ParamValue]:
    """Every parameter the controller node declares: its default, or the value in `values`
    (arrays copied)."""
    return declared_values(PARAMETER_GROUPS, values)


def build_law(name: str, model: DivingPlaneModel, values: Mapping[str, ParamValue], *,
              profile_name: str, engage: bool = False,
              allow_unstable: bool = False) -> ControlLaw:
    """The law `name` designed on `model` with its parameters `values` ({short name: value},
    defaults where not given); with `engage` (it is to run) and not `allow_unstable`, also
    refused where the minimum-phase guard forbids it (supervisor.guard_refusal).
    LawConfigError with the reason."""
    if name not in LAWS:
        raise LawConfigError(f'unknown controller {name!r}; valid: {sorted(LAWS)}')
    if engage and not allow_unstable:
        refusal = guard_refusal(LAWS[name], model, LAWS.values(), profile_name)
        if refusal:
            raise LawConfigError(refusal)
    return make_law(name, model, values)


def reference_spec(values: Mapping[str, ParamValue], model: DivingPlaneModel,
                   plausible: PlausibleRange, profile_name: str) -> ReferenceSpec:
    """The generated reference (thesis 4.7) of the `reference.*` values ({short name: value},
    all of them), made feasible for `model` (speed, acceleration); ValueError when it can
    leave the vehicle's rated depth (supervisor.reference_refusal)."""
    fields: dict[str, Any] = dict(values)
    fields['kind'] = fields.pop('type')
    fields['waypoints'] = tuple(fields['waypoints'])
    spec = ReferenceSpec(**fields).for_model(model)
    refusal = reference_refusal(spec, plausible, profile_name)
    if refusal:
        raise ValueError(refusal)
    return spec


@dataclass
class ControllerSetup:
    """Everything auv_controller runs on, ROS-free (controller_from_parameters)."""

    profile: VehicleProfile
    plausible: PlausibleRange
    model: DivingPlaneModel        # the nominal model with the chosen actuator
    lockstep: bool
    event_driven: bool             # answer each estimate as it arrives (trigger input, lockstep)
    period_ns: int                 # the control period (1 / control_rate)
    supervisor: ControllerSupervisor


def controller_from_parameters(values: Mapping[str, object] | None = None, *,
                               lockstep: bool, check_all: bool = False,
                               profile: VehicleProfile | None = None) -> ControllerSetup:
    """The controller's core objects from its parameter values (module docstring), as
    ControllerNode builds them: `vehicle_profile` (or the already loaded `profile`, which must
    be that one), the actuator the laws design for (`actuator`), the depth_setpoint within the
    rated depth, the law `controller` and `fallback_controller` with their `<law>.*`
    parameters under the minimum-phase guard (unless allow_unstable_zero_dynamics), the
    envelope, the reference, `trigger` and the supervisor of `control_rate`,
    `stale_periods`, `fresh_samples` on the clock `lockstep` says (the sim's, use_sim_time).
    `check_all` builds every law with its parameters first, as the node does at start-up to
    refuse an unusable one it could switch to (a batch of runs leaves it off). ValueError
    (LawConfigError, ProfileError) with the reason."""
    p = controller_values(values)
    if profile is None:
        profile = load_profile(p['vehicle_profile'])
    plausible = plausible_range(profile)
    # The laws design for the chosen actuator, and the supervisor bounds by it.
    actuator = controller_actuator(p['actuator'], profile.actuator, profile.name)
    model = with_actuator(DivingPlaneModel.from_profile(profile), actuator)
    refusal = depth_refusal('depth_setpoint', p['depth_setpoint'], plausible, profile.name)
    if refusal:
        raise ValueError(refusal)

    def build(name: str, engage: bool) -> ControlLaw:
        return build_law(name, model, group_values(p, f'{name}.'), profile_name=profile.name,
                         engage=engage, allow_unstable=p['allow_unstable_zero_dynamics'])
    if check_all:
        for name in LAWS:                 # every law's parameters must be usable
            build(name, engage=False)
    law = build(p['controller'], engage=True)
    fallback = build(p['fallback_controller'], engage=True)
    envelope = Envelope(**group_values(p, 'envelope.'))
    reference = reference_spec(group_values(p, 'reference.'), model, plausible, profile.name)
    trigger = p['trigger']
    if trigger not in TRIGGERS:
        raise ValueError(f'trigger {trigger!r}: valid are {", ".join(TRIGGERS)}')
    period_ns = round(1e9 / p['control_rate'])
    event_driven = lockstep or trigger == 'input'
    supervisor = ControllerSupervisor(
        law, fallback, envelope, reference, period_ns=period_ns,
        stale_periods=p['stale_periods'], fresh_samples=p['fresh_samples'],
        event_driven=event_driven, depth_reference=p['depth_setpoint'], plausible=plausible,
        future_tolerance_ns=future_tolerance_ns(lockstep, period_ns * 1e-9),
        profile_name=profile.name, lockstep=lockstep, model=model,
        refusals_off_path=not lockstep)      # real time: a step's verdict off the control path
    return ControllerSetup(profile, plausible, model, lockstep, event_driven, period_ns,
                           supervisor)
