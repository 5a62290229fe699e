"""Declare ROS parameters from ROS-free ParamSpecs, with descriptors (description, range,
read-only) from the same fields that `ParamSpec.validate` checks, and accept integers where
doubles are expected (`ros2 param set` sends `1`)."""

from __future__ import annotations

import math
from typing import Callable, Iterable, Mapping, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.node import Node
from rclpy.parameter import Parameter

from auv_model.params import ParamGroups, ParamSpec, ParamValue

T = TypeVar('T')

_ROS_TYPES = {
    'double': ParameterType.PARAMETER_DOUBLE,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'integer': ParameterType.PARAMETER_INTEGER,
    'bool': ParameterType.PARAMETER_BOOL,
    'string': ParameterType.PARAMETER_STRING,
}


class ConfigurationError(RuntimeError):
    """A node cannot start with the parameters it was given; the message says why."""


def descriptor_for(name: str, spec: ParamSpec) -> ParameterDescriptor:
    """The descriptor of `name`: its type, description, read-only flag and the spec's range
    (ROS checks it for numbers; an array's length and element range are stated in
    additional_constraints, checked by `coerce` at declaration and by make_law /
    make_observer when a node rebuilds a law or an observer)."""
    descriptor = ParameterDescriptor(name=name, type=_ROS_TYPES[spec.kind],
                                     description=spec.description, read_only=spec.read_only)
    bounded = spec.minimum is not None or spec.maximum is not None
    if spec.kind == 'double' and bounded:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if spec.minimum is None else float(spec.minimum),
            to_value=math.inf if spec.maximum is None else float(spec.maximum), step=0.0)]
    if spec.kind == 'integer' and bounded:
        descriptor.integer_range = [IntegerRange(
            from_value=-2 ** 63 if spec.minimum is None else int(spec.minimum),
            to_value=2 ** 63 - 1 if spec.maximum is None else int(spec.maximum), step=1)]
    if spec.kind == 'double_array' and (bounded or spec.length is not None):
        descriptor.additional_constraints = spec.valid()
    return descriptor


def coerce(spec: ParamSpec, value: ParamValue, name: str | None = None) -> ParamValue:
    """The value in the spec's kind if the spec allows it (`ParamSpec.validate`: integers
    become doubles, integer arrays double arrays); ValueError naming `name` (default: the
    spec's name) and what is valid otherwise."""
    return spec.validate(value, name)


class ParameterSet:
    """The ParamSpecs a node declares, by full ROS name."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.specs: dict[str, ParamSpec] = {}
        node.add_pre_set_parameters_callback(self._coerce_numbers)

    def declare(self, specs: Iterable[ParamSpec], prefix: str = '') -> None:
        """Declare each spec as `prefix + spec.name`; a command-line or params-file override of
        the wrong numeric kind (1 for 1.0) is converted, one the spec does not allow is a
        ConfigurationError naming the parameter and what is valid."""
        for spec in specs:
            name = prefix + spec.name
            self.specs[name] = spec
            probe = ParameterDescriptor(name=name, dynamic_typing=True)
            given = self._node.declare_parameter(name, spec.default, probe).value
            self._node.undeclare_parameter(name)
            try:
                value = coerce(spec, given, name)
            except ValueError as exc:
                raise ConfigurationError(str(exc)) from exc
            self._node.declare_parameter(name, value, descriptor_for(name, spec),
                                         ignore_override=True)

    def declare_groups(self, groups: ParamGroups) -> None:
        """Declare every (prefix, specs) group of a node's parameter declaration."""
        for prefix, specs in groups:
            self.declare(specs, prefix)

    def value(self, name: str) -> ParamValue:
        value = self._node.get_parameter(name).value
        return list(value) if self.specs[name].kind == 'double_array' else value

    def values(self, prefix: str) -> dict[str, ParamValue]:
        """{short name: value} of every declared parameter under `prefix`."""
        return {name[len(prefix):]: self.value(name) for name in self.specs
                if name.startswith(prefix)}

    def _coerce_numbers(self, parameters: list[Parameter]) -> list[Parameter]:
        """Integers for a double (array) become floats; nothing is refused here (the
        descriptor and the nodes' callbacks refuse with the reason)."""
        converted = []
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is not None and spec.kind == 'double' \
                    and parameter.type_ == Parameter.Type.INTEGER:
                parameter = Parameter(parameter.name, value=float(parameter.value))
            elif spec is not None and spec.kind == 'double_array' \
                    and parameter.type_ == Parameter.Type.INTEGER_ARRAY:
                parameter = Parameter(parameter.name,
                                      value=[float(v) for v in parameter.value])
            converted.append(parameter)
        return converted


def short_names(proposed: Mapping[str, ParamValue], prefix: str) -> dict[str, ParamValue]:
    """{short name: value} of the proposed `prefix.name` parameters (arrays as lists)."""
    return {name.split('.', 1)[1]: (value if isinstance(value, (str, bool, int, float))
                                    else list(value))
            for name, value in proposed.items() if name.startswith(prefix + '.')}


def validate_selection(proposed: Mapping[str, ParamValue], selector: str, active: str,
                       registry: Iterable[str], build: Callable[[str, dict], T]
                       ) -> tuple[bool, T | None]:
    """Check proposed changes to a registry-selected component (a law, an observer): each
    touched entry is rebuilt with its new `<entry>.<param>` values, so bad values are refused
    even for an entry that is not running. Returns (the running one changes, its rebuild);
    `build` raises with the reason when a value cannot be used."""
    name = proposed.get(selector, active)
    touched = {key.split('.', 1)[0] for key in proposed if '.' in key}
    for other in (touched & set(registry)) - {name}:
        build(other, short_names(proposed, other))
    if name != active or name in touched:
        return True, build(name, short_names(proposed, name))
    return False, None
