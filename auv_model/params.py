"""ROS-free description of a tunable parameter, so that a control law or an observer declares
its own parameters and a node turns them into ROS parameters with descriptors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

ParamValue = Union[bool, int, float, str, list]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its kind ('double', 'double_array', 'integer', 'bool', 'string'), default,
    a description (units and what is valid) and, for scalars, an inclusive range."""

    name: str
    kind: str
    default: ParamValue
    description: str
    minimum: float | None = None
    maximum: float | None = None
    read_only: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ('double', 'double_array', 'integer', 'bool', 'string'):
            raise ValueError(f'unknown parameter kind {self.kind!r}')
