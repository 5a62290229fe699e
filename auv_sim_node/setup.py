"""auv_sim's core objects from its parameter values, ROS-free: the vehicle (the profile scaled
by the perturbation factors), the plant of thesis eq. 3.2 with its fin and sensor noise, the
sample schedule (lockstep or real time), the command stamp checks and the command watchdog.
SimNode builds itself from these, and so do auv_tools.core_loop and any loop that runs the sim's
core without a node: the logic exists once.

`values` is a plain dict {parameter name: value} with the names the node declares
(auv_sim_node.parameters.PARAMETER_GROUPS, e.g. 'seed', 'parameter_scale.Mw'); a name not
given takes its declared default. The values are used as given: a node's ParameterSet (or
auv_tools.core_loop.NodeParameters) has checked each against its ParamSpec. A value the sim
cannot run with is a ValueError with the reason (the node's ConfigurationError)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue, declared_values
from auv_model.plausibility import PlausibleRange, future_tolerance_ns, plausible_range
from auv_model.profiles import VehicleProfile, load_profile, perturbation_factors
from auv_sim_node.lockstep import (OVERRUN_PERIODS, CommandStamps, LockstepScheduler,
                                   RealTimeSchedule, end_step_for, never_held)
from auv_sim_node.parameters import (ACTUATOR_TUNABLES, PARAMETER_GROUPS, PLANT_TUNABLES,
                                     actuator_refusal)
from auv_sim_node.plant import PlantConfig, PlantSimulator, actuator_fields
from auv_sim_node.watchdog import CommandWatchdog, command_source_refusal, timeout_action_refusal


def sim_values(values: Mapping[str, object] | None = None) -> dict[str, ParamValue]:
    """Every parameter the sim declares: its default, or the value in `values` (arrays
    copied)."""
    return declared_values(PARAMETER_GROUPS, values)


@dataclass
class SimPlant:
    """The simulated vehicle: `nominal` as loaded, `profile` scaled by `factors` (thesis 4.5.2's
    parametric uncertainty, from `parameter_scale.*`, `parameter_uncertainty_percent` and
    `seed`), its model and plausible range, the fin mode (`actuator`) and the plant."""

    nominal: VehicleProfile
    profile: VehicleProfile
    factors: dict[str, float]
    actuator_mode: str
    model: DivingPlaneModel
    bounds: PlausibleRange
    plant: PlantSimulator


def plant_from_parameters(values: Mapping[str, object] | None = None,
                          nominal: VehicleProfile | None = None) -> SimPlant:
    """The plant of thesis eq. 3.2 (RK4, auv_sim_node.plant) as the sim builds it from its
    parameter values (module docstring): `vehicle_profile` (or the already loaded `nominal`,
    which must be that profile: a batch of runs loads it once) scaled by the perturbation
    factors, the fin from `actuator` (`profile`: the profile's actuator section, the explicit
    fin parameters must be 0; `ideal`: those parameters), the sensor noise, the initial state
    and the seed. ValueError (a ProfileError is one) with the reason."""
    p = sim_values(values)
    if nominal is None:
        nominal = load_profile(p['vehicle_profile'])
    factors = perturbation_factors(
        {name[len('parameter_scale.'):]: value for name, value in p.items()
         if name.startswith('parameter_scale.')},
        p['parameter_uncertainty_percent'], p['seed'])
    profile = nominal.scaled(factors)
    mode = p['actuator']
    refusal = actuator_refusal(mode, nominal.name, nominal.actuator,
                               {name: p[name] for name in ACTUATOR_TUNABLES})
    if refusal is not None:
        raise ValueError(refusal)
    tunables = {name: p[name] for name in PLANT_TUNABLES}
    if mode == 'profile':
        tunables.update(actuator_fields(nominal.actuator))
    model = DivingPlaneModel.from_profile(profile)
    bounds = plausible_range(profile)
    plant = PlantSimulator(model, p['initial_state'], PlantConfig(
        integration_step=p['integration_step'], seed=p['seed'], **tunables), bounds)
    return SimPlant(nominal, profile, factors, mode, model, bounds, plant)


@dataclass
class SimSetup:
    """Everything auv_sim runs on, ROS-free (sim_from_parameters)."""

    vehicle: SimPlant
    lockstep: bool
    period_ns: int                 # the sample period T of t_k = k T (1 / sensor_rate)
    end_step: int | None           # the step of end_time; None: never
    schedule: LockstepScheduler | RealTimeSchedule
    command_stamps: CommandStamps
    watchdog: CommandWatchdog      # real time only: off (timeout 0) in lockstep

    @property
    def plant(self) -> PlantSimulator:
        return self.vehicle.plant

    @property
    def period(self) -> float:
        """T in s."""
        return self.period_ns * 1e-9


def _no_audience() -> int:
    return 0


def sim_from_parameters(values: Mapping[str, object] | None = None, *,
                        subscriber_count: Callable[[], int] = _no_audience,
                        held: Callable[[], bool] = never_held,
                        nominal: VehicleProfile | None = None) -> SimSetup:
    """The sim's core objects from its parameter values (module docstring), as SimNode builds
    them: the checks of command_timeout_action and command_source, the plant
    (plant_from_parameters), the sample schedule of `sensor_rate` up to `end_time` (lockstep:
    LockstepScheduler asking `subscriber_count`, the ground_truth subscribers, and `held`,
    whether something holds t = 0, at t = 0 only; else RealTimeSchedule), the command stamp
    checks (lockstep: the future tolerance of the lockstep clock, unordered) and the command
    watchdog (real time only). ValueError with the reason for values the sim refuses."""
    p = sim_values(values)
    for refusal in (timeout_action_refusal(p['command_timeout_action']),
                    command_source_refusal(p['command_source'])):
        if refusal is not None:
            raise ValueError(refusal)
    vehicle = plant_from_parameters(p, nominal)
    lockstep = bool(p['lockstep'])
    period_ns = round(1e9 / p['sensor_rate'])
    end_step = end_step_for(p['end_time'], period_ns)
    schedule: LockstepScheduler | RealTimeSchedule = (
        LockstepScheduler(period_ns, end_step, p['lockstep_timeout'], p['lockstep_start_delay'],
                          p['lockstep_min_subscribers'], subscriber_count, held=held)
        if lockstep else RealTimeSchedule(period_ns, end_step))
    stamps = CommandStamps(future_tolerance_ns(lockstep, period_ns * 1e-9), ordered=not lockstep)
    watchdog = CommandWatchdog(0.0 if lockstep else p['command_timeout'],
                               p['command_timeout_action'], round(OVERRUN_PERIODS * period_ns))
    return SimSetup(vehicle, lockstep, period_ns, end_step, schedule, stamps, watchdog)
