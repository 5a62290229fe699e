"""Vehicle profiles: YAML files with the hydrodynamic and physical coefficients of thesis
Appendix A.1, each with its unit, validated strictly (unknown, missing or non-numeric keys are
errors that name the key)."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

# Coefficient name -> the unit the file must state (thesis A.1; see docs/model.md for why the
# fin coefficients are per radian with the u^2 folded in: that is how A.2 uses them).
COEFFICIENT_UNITS: dict[str, str] = {
    'm': 'kg',
    'Iy': 'kg m^2',
    'u': 'm/s',
    'Zw': 'kg/s',
    'Zq': 'kg m/s',
    'Zwdot': 'kg',
    'Xudot': 'kg',
    'Mw': 'kg m/s',
    'Mq': 'kg m^2/s',
    'Mqdot': 'kg m^2',
    'Zuud': 'N/rad',
    'Muud': 'N m/rad',
}
# The coefficients a parametric-uncertainty study may scale (everything but mass, inertia, speed).
HYDRODYNAMIC_COEFFICIENTS = ('Zw', 'Zq', 'Zwdot', 'Xudot', 'Mw', 'Mq', 'Mqdot', 'Zuud', 'Muud')
_TOP_LEVEL_KEYS = {'profile', 'description', 'coefficients'}
PROFILE_DIR_ENV = 'AUV_PROFILE_PATH'


class ProfileError(ValueError):
    """A vehicle profile file or name that cannot be used; the message names the key."""


@dataclass(frozen=True)
class VehicleProfile:
    """Coefficients of one vehicle (SI units, as in thesis Appendix A.1)."""

    name: str
    description: str
    m: float
    Iy: float
    u: float
    Zw: float
    Zq: float
    Zwdot: float
    Xudot: float
    Mw: float
    Mq: float
    Mqdot: float
    Zuud: float
    Muud: float

    def scaled(self, factors: Mapping[str, float]) -> 'VehicleProfile':
        """Return a copy with hydrodynamic coefficients multiplied by the given factors."""
        unknown = set(factors) - set(HYDRODYNAMIC_COEFFICIENTS)
        if unknown:
            raise ProfileError(f'cannot scale {sorted(unknown)}: scalable coefficients are '
                               f'{list(HYDRODYNAMIC_COEFFICIENTS)}')
        changes = {k: getattr(self, k) * float(f) for k, f in factors.items()}
        return dataclasses.replace(self, **changes)


def profile_search_path() -> list[Path]:
    """Directories searched for `<name>.yaml`: $AUV_PROFILE_PATH entries, then the repo's
    config/vehicles, then an installed share/<pkg>/config/vehicles."""
    dirs = [Path(p) for p in os.environ.get(PROFILE_DIR_ENV, '').split(os.pathsep) if p]
    here = Path(__file__).resolve().parent
    dirs.append(here.parent / 'config' / 'vehicles')
    for prefix in (Path(os.sys.prefix), *[Path(p) for p in os.environ.get(
            'AMENT_PREFIX_PATH', '').split(os.pathsep) if p]):
        dirs.append(prefix / 'share' / 'auv_diving_control' / 'config' / 'vehicles')
    return dirs


def resolve_profile_path(name_or_path: str) -> Path:
    """A profile given by file path, or by name looked up on the profile search path."""
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml') or os.sep in name_or_path:
        if candidate.is_file():
            return candidate
        raise ProfileError(f'vehicle profile file {name_or_path!r} does not exist')
    searched = profile_search_path()
    for directory in searched:
        path = directory / f'{name_or_path}.yaml'
        if path.is_file():
            return path
    available = sorted({p.stem for d in searched if d.is_dir() for p in d.glob('*.yaml')})
    raise ProfileError(f'unknown vehicle profile {name_or_path!r}; available: {available}')


def _refuse_unknown(mapping: dict, valid: list[str], what: str, valid_word: str) -> None:
    for key in mapping:
        if key not in valid:
            raise ProfileError(f'{what} {key!r}; {valid_word}: {valid}')


def parse_profile(data: Any, source: str = '<profile>') -> VehicleProfile:
    """Validate a parsed profile document and build the VehicleProfile."""
    if not isinstance(data, dict):
        raise ProfileError(f'{source}: a profile is a mapping with keys {sorted(_TOP_LEVEL_KEYS)}')
    _refuse_unknown(data, sorted(_TOP_LEVEL_KEYS), f'{source}: unknown key', 'allowed')
    for key in ('profile', 'coefficients'):
        if key not in data:
            raise ProfileError(f'{source}: missing key {key!r}')
    coefficients = data['coefficients']
    if not isinstance(coefficients, dict):
        raise ProfileError(f'{source}: key coefficients must be a mapping')
    _refuse_unknown(coefficients, list(COEFFICIENT_UNITS), f'{source}: unknown coefficient',
                    'known')
    values: dict[str, float] = {}
    for key, unit in COEFFICIENT_UNITS.items():
        if key not in coefficients:
            raise ProfileError(f'{source}: missing coefficient {key!r} [{unit}]')
        entry = coefficients[key]
        if not isinstance(entry, dict) or set(entry) != {'value', 'unit'}:
            raise ProfileError(f'{source}: coefficient {key!r} must be {{value: <number>, '
                               f'unit: {unit!r}}}')
        value = entry['value']
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ProfileError(f'{source}: coefficient {key!r} has non-numeric or non-finite '
                               f'value {value!r}')
        if entry['unit'] != unit:
            raise ProfileError(f'{source}: coefficient {key!r} has unit {entry["unit"]!r}; '
                               f'expected {unit!r}')
        values[key] = float(value)
    for key in ('m', 'Iy', 'u'):
        if values[key] <= 0.0:
            raise ProfileError(f'{source}: coefficient {key!r} must be positive')
    if values['m'] - values['Zwdot'] <= 0.0 or values['Iy'] - values['Mqdot'] <= 0.0:
        raise ProfileError(f'{source}: coefficients Zwdot/Mqdot give a non-positive '
                           'effective mass or inertia (m - Zwdot, Iy - Mqdot)')
    name = data['profile']
    if not isinstance(name, str) or not name:
        raise ProfileError(f'{source}: key profile must be a non-empty string')
    description = data.get('description', '')
    if not isinstance(description, str):
        raise ProfileError(f'{source}: key description must be a string')
    return VehicleProfile(name=name, description=description, **values)


def load_profile(name_or_path: str) -> VehicleProfile:
    """Load a vehicle profile by name (e.g. 'remus_thesis') or by YAML file path."""
    path = resolve_profile_path(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ProfileError(f'{path}: not valid YAML: {exc}') from exc
    return parse_profile(data, str(path))


def perturbation_factors(scales: Mapping[str, float], random_percent: float,
                         seed: int) -> dict[str, float]:
    """Factors for VehicleProfile.scaled: each hydrodynamic coefficient's fixed scale times a
    uniform draw in [1 - X/100, 1 + X/100] (X = random_percent) from its own seeded stream
    (independent of the noise and input-uncertainty streams of the plant)."""
    unknown = set(scales) - set(HYDRODYNAMIC_COEFFICIENTS)
    if unknown:
        raise ProfileError(f'cannot scale {sorted(unknown)}: scalable coefficients are '
                           f'{list(HYDRODYNAMIC_COEFFICIENTS)}')
    if not 0.0 <= random_percent < 100.0:
        raise ProfileError(f'parametric uncertainty {random_percent} % must be in [0, 100)')
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))
    draws = rng.uniform(-1.0, 1.0, len(HYDRODYNAMIC_COEFFICIENTS)) * random_percent / 100.0
    return {name: float(scales.get(name, 1.0)) * (1.0 + float(draw))
            for name, draw in zip(HYDRODYNAMIC_COEFFICIENTS, draws)}
