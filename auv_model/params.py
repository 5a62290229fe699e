"""ROS-free description of a tunable parameter and the one check of its values: a control law,
an observer or a node declares its parameters as ParamSpecs; the nodes turn them into ROS
parameters with descriptors, and the nodes, make_law / make_observer and auv_bag check every
value with `ParamSpec.validate` (kind, inclusive range, array length and element range)."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Iterable, Mapping, Union

ParamValue = Union[bool, int, float, str, list]

KINDS = ('double', 'double_array', 'integer', 'bool', 'string')
MAX_ARRAY_LENGTH = 64          # elements of a double array without a stated length
MAX_STRING_LENGTH = 256        # characters of a string parameter
# The `trigger` values of the observer and the controller: estimate / command on each new input,
# or on a timer at their publish_rate / control_rate.
TRIGGERS = ('input', 'timer')


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its kind ('double', 'double_array', 'integer', 'bool', 'string'), default,
    a description (units and what is valid), the inclusive range [minimum, maximum] of a number
    or of every element of a double array (None: unbounded on that side), the length of a
    double array (None: 1 to `max_length` elements) and whether it can only be given at
    start-up. A string is at most MAX_STRING_LENGTH printable characters (no control
    characters: DDS would cut a string at an embedded NUL). The default must be valid and of
    the spec's kind."""

    name: str
    kind: str
    default: ParamValue
    description: str
    minimum: float | None = None
    maximum: float | None = None
    read_only: bool = False
    length: int | None = None
    max_length: int = MAX_ARRAY_LENGTH

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'unknown parameter kind {self.kind!r}')
        if self.length is not None and self.kind != 'double_array':
            raise ValueError(f'{self.name}: only a double_array has a length')
        if self.kind in ('bool', 'string') and (self.minimum is not None
                                                or self.maximum is not None):
            raise ValueError(f'{self.name}: a {self.kind} has no range')
        if repr(self.validate(self.default)) != repr(self.default):
            raise ValueError(f'{self.name}: default {self.default!r} is not of kind {self.kind}')

    def valid(self) -> str:
        """What is valid, in words: 'a finite number in [1e-06, 1e+06]', 'a list of 4 finite
        numbers', 'an integer >= 0', ..."""
        bounds = _bounds(self.minimum, self.maximum)
        if self.kind == 'double':
            return 'a finite number' + bounds
        if self.kind == 'integer':
            return 'an integer' + bounds
        if self.kind == 'bool':
            return 'true or false'
        if self.kind == 'string':
            return f'a string of at most {MAX_STRING_LENGTH} printable characters'
        count = f'1 to {self.max_length} ' if self.length is None else f'{self.length} '
        return f'a list of {count}finite numbers' + (f', each{bounds}' if bounds else '')

    def validate(self, value: object, label: str | None = None) -> ParamValue:
        """`value` in the spec's kind (an integer given for a double becomes a float, any
        sequence of numbers for a double array a list of floats) when it is valid; otherwise
        ValueError '<label> = <value>: must be <what is valid>' (label: the name by default,
        e.g. 'lqr.r' for a law's parameter)."""
        label = self.name if label is None else label
        if self.kind == 'double':
            if _is_finite_real(value) and self._within(value):
                return float(value)
        elif self.kind == 'integer':
            if isinstance(value, numbers.Integral) and not isinstance(value, bool) \
                    and self._within(value):
                return int(value)
        elif self.kind == 'bool':
            if isinstance(value, bool):
                return value
        elif self.kind == 'string':
            if isinstance(value, str) and len(value) <= MAX_STRING_LENGTH \
                    and value.isprintable():
                return value
        else:
            items = _items(value)
            if items is not None:
                value = items               # shown as given, also when it was an iterator
                if self.length is not None and len(items) != self.length:
                    raise ValueError(f'{label} = {_show(items)}: expected {self.length} '
                                     f'{self.name}, got {len(items)}; must be {self.valid()}')
                if self.length is None and not 1 <= len(items) <= self.max_length:
                    raise ValueError(f'{label}: {len(items)} elements; must be {self.valid()}')
                if all(_is_finite_real(v) and self._within(v) for v in items):
                    return [float(v) for v in items]
        raise ValueError(f'{label} = {_show(value)}: must be {self.valid()}')

    def _within(self, value: float) -> bool:
        return (self.minimum is None or value >= self.minimum) \
            and (self.maximum is None or value <= self.maximum)


# A node's declaration: (prefix, specs) groups, each spec declared as `prefix + spec.name`.
ParamGroups = Iterable[tuple[str, Iterable[ParamSpec]]]


def defaults(specs: Iterable[ParamSpec]) -> dict[str, ParamValue]:
    """{name: default} of the specs (arrays copied: a caller cannot change a declaration)."""
    return {spec.name: list(spec.default) if isinstance(spec.default, list) else spec.default
            for spec in specs}


def validate_values(specs: Iterable[ParamSpec], values: Mapping[str, object],
                    owner: str) -> dict[str, ParamValue]:
    """{name: validated value} of every given value, each checked against its spec and named
    '<owner>.<name>' in the error; ValueError for a name no spec declares (listing the valid
    ones) or for the first invalid value."""
    by_name = {spec.name: spec for spec in specs}
    checked = {}
    for name, value in values.items():
        if name not in by_name:
            raise ValueError(f'{owner} has no parameter {name!r}; valid: {sorted(by_name)}')
        checked[name] = by_name[name].validate(value, f'{owner}.{name}')
    return checked


def parameter_values(specs: Iterable[ParamSpec], values: Mapping[str, object],
                     owner: str) -> dict[str, ParamValue]:
    """The defaults of the specs with the given values validated on top (validate_values)."""
    specs = tuple(specs)
    return {**defaults(specs), **validate_values(specs, values, owner)}


def declared_parameters(groups: ParamGroups) -> dict[str, ParamSpec]:
    """{full name: spec} of a node's declaration, in declaration order."""
    return {prefix + spec.name: spec for prefix, specs in groups for spec in specs}


def declared_values(groups: ParamGroups,
                    values: Mapping[str, object] | None = None) -> dict[str, ParamValue]:
    """Every parameter a node declares (by full name): its default, or the value in `values`
    (arrays copied); not validated (the node's ParameterSet or core_loop's NodeParameters
    validates first)."""
    given = dict(values or {})
    complete: dict[str, ParamValue] = {}
    for name, spec in declared_parameters(groups).items():
        value = given.get(name, spec.default)
        complete[name] = list(value) if isinstance(value, (list, tuple)) else value
    return complete


def group_values(values: Mapping[str, ParamValue], prefix: str) -> dict[str, ParamValue]:
    """{short name: value} of the values under `prefix` (ParameterSet.values)."""
    return {name[len(prefix):]: value for name, value in values.items()
            if name.startswith(prefix)}


def describe_values(values: Mapping[str, object]) -> str:
    """'name = value, ...' of a parameter dict, each value as given (cut like a refusal's)."""
    return ', '.join(f'{name} = {_show(value)}' for name, value in values.items())


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_finite_real(value: object) -> bool:
    """A real number (not a bool) that is finite as a float (an integer beyond the float
    range, e.g. 10**400, is not)."""
    if not _is_real(value):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _items(value: object) -> list | None:
    """The elements of a sequence given for an array; None for a scalar or a string."""
    if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
        return None
    try:
        return list(value)
    except TypeError:                   # a 0-d numpy array
        return None


def _number(value: float) -> str:
    return str(int(value)) if isinstance(value, numbers.Integral) else f'{value:g}'


def _bounds(minimum: float | None, maximum: float | None) -> str:
    if minimum is not None and maximum is not None:
        return f' in [{_number(minimum)}, {_number(maximum)}]'
    if minimum is not None:
        return f' >= {_number(minimum)}'
    if maximum is not None:
        return f' <= {_number(maximum)}'
    return ''


def _show(value: object, limit: int = 120) -> str:
    """A given value as the user wrote it (numpy scalars as plain numbers), cut to `limit`
    characters."""
    text = _shown(value)
    return text if len(text) <= limit else text[:limit - 5] + ' ...' + text[-1]


def _shown(value: object) -> str:
    if isinstance(value, (bool, str, bytes)):
        return repr(value)
    if isinstance(value, numbers.Integral):
        try:
            return str(int(value))
        except ValueError:          # beyond Python's digit limit for int -> str (4300)
            return f'<an integer of {int(value).bit_length()} bits>'
    if isinstance(value, numbers.Real):
        try:
            return repr(float(value))
        except OverflowError:       # e.g. a Fraction beyond the float range
            return f'<{type(value).__name__} beyond the float range>'
    items = _items(value)
    if items is None:
        return repr(value)
    return '[' + ', '.join(_shown(v) for v in items[:MAX_ARRAY_LENGTH + 1]) + ']'
