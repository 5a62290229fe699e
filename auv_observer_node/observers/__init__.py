"""Registry of state observers: adding one is one module plus one line here."""

from __future__ import annotations

from typing import Mapping

from auv_model.model import DivingPlaneModel
from auv_model.params import ParamValue
from auv_observer_node.observers.base import ObserverConfigError, StateObserver
from auv_observer_node.observers.hgo_full import FullHighGainObserver
from auv_observer_node.observers.hgo_reduced import ReducedHighGainObserver
from auv_observer_node.observers.luenberger import LuenbergerObserver

OBSERVERS: dict[str, type[StateObserver]] = {
    LuenbergerObserver.name: LuenbergerObserver,
    ReducedHighGainObserver.name: ReducedHighGainObserver,
    FullHighGainObserver.name: FullHighGainObserver,
}
# `none` disables estimation: the node publishes nothing (remap the controller to ground_truth).
NO_OBSERVER = 'none'


def default_parameters(name: str) -> dict[str, ParamValue]:
    return {spec.name: spec.default for spec in OBSERVERS[name].parameters}


def make_observer(name: str, model: DivingPlaneModel, sample_period: float,
                  params: Mapping[str, ParamValue] | None = None) -> StateObserver:
    if name not in OBSERVERS:
        raise ObserverConfigError(f'unknown observer {name!r}; valid: '
                                  f'{sorted([*OBSERVERS, NO_OBSERVER])}')
    values = default_parameters(name)
    values.update(params or {})
    return OBSERVERS[name](model, values, sample_period)


__all__ = ['OBSERVERS', 'NO_OBSERVER', 'ObserverConfigError', 'StateObserver',
           'default_parameters', 'make_observer']
