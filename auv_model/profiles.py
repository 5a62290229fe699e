"""Vehicle profiles: YAML files with the hydrodynamic and physical coefficients of thesis
Appendix A.1, each with its unit, validated strictly (unknown, missing or non-numeric keys are
errors that name the key).

A profile file is read defensively, since its path is a parameter anyone can give: at most
MAX_PROFILE_BYTES (64 KiB; a shipped profile is 1.3 KB), UTF-8 text, and at most
MAX_PROFILE_DEPTH (8) levels of nested mappings and lists (a profile has 3). The nesting is
counted on libyaml's event stream (`read_yaml_file`), which is refused at the first level too
deep, before a document is built; libyaml itself refuses flow collections nested more than
1000 deep while it scans ahead. PyYAML's pure-Python scanner is quadratic in the depth of flow
collections and its composer recursive: `[` * 10**5 reaches neither. Every failure (missing,
unreadable, too large, binary, too deep, invalid YAML, wrong structure or value) is a
ProfileError naming the file and the key; values in messages are shortened (reprlib).

Each coefficient is a finite number with |value| <= MAX_COEFFICIENT (1e12); m, Iy and u are
positive, and the effective mass and inertia m - Zwdot, Iy - Mqdot are at least
MIN_EFFECTIVE_INERTIA (1e-6 kg, kg m^2), so the A.2 coefficients are finite.

An optional key `actuator` states the stern-plane actuator (issue 10; auv_model.actuator):
`{angle_limit: {value, unit: rad}, rate_limit: {value, unit: rad/s}, time_constant: {value,
unit: s}}`, every field required, each a finite number: angle_limit in (0, pi/2], rate_limit
> 0, time_constant >= 0. A profile without it has the thesis's ideal actuator
(IDEAL_ACTUATOR)."""

from __future__ import annotations

import dataclasses
import math
import os
import reprlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from auv_model.actuator import IDEAL_ACTUATOR, ActuatorSpec
from auv_model.config_paths import config_dirs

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
_TOP_LEVEL_KEYS = {'profile', 'description', 'coefficients', 'max_depth', 'actuator'}
# Field of the optional `actuator` section -> the unit the file must state (ActuatorSpec).
ACTUATOR_UNITS: dict[str, str] = {
    'angle_limit': 'rad',
    'rate_limit': 'rad/s',
    'time_constant': 's',
}
# Rated depth (m) of a profile that does not state one: the REMUS 100's (Hydroid). Depth
# readings, estimates and setpoints beyond it are implausible (auv_model.plausibility).
DEFAULT_MAX_DEPTH = 100.0
PROFILE_DIR_ENV = 'AUV_PROFILE_PATH'
MAX_PROFILE_BYTES = 64 * 1024
MAX_PROFILE_DEPTH = 8                # nested mappings/lists (a profile document has 3)
MAX_COEFFICIENT = 1e12               # |value| of any coefficient, in its unit
MIN_EFFECTIVE_INERTIA = 1e-6         # m - Zwdot (kg) and Iy - Mqdot (kg m^2)
# libyaml (PyYAML's C binding, in PyYAML's wheels) parses iteratively and refuses more than
# 1000 levels itself; the pure-Python loader is the fallback where it is missing.
_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
_OPENING = (yaml.MappingStartEvent, yaml.SequenceStartEvent)
_CLOSING = (yaml.MappingEndEvent, yaml.SequenceEndEvent)
_SHORT = reprlib.Repr()
_SHORT.maxstring = _SHORT.maxother = 60
_SHORT.maxlevel = 2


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
    max_depth: float = DEFAULT_MAX_DEPTH      # m, rated depth (optional key `max_depth`)
    # The stern-plane actuator (optional key `actuator`); the thesis's ideal one without it.
    actuator: ActuatorSpec = IDEAL_ACTUATOR

    def scaled(self, factors: Mapping[str, float]) -> 'VehicleProfile':
        """Return a copy with hydrodynamic coefficients multiplied by the given factors."""
        unknown = set(factors) - set(HYDRODYNAMIC_COEFFICIENTS)
        if unknown:
            raise ProfileError(f'cannot scale {sorted(unknown)}: scalable coefficients are '
                               f'{list(HYDRODYNAMIC_COEFFICIENTS)}')
        changes = {k: getattr(self, k) * float(f) for k, f in factors.items()}
        return dataclasses.replace(self, **changes)


def profile_search_path() -> list[Path]:
    """Directories searched for `<name>.yaml`: $AUV_PROFILE_PATH entries, then the vehicles/
    folder of every candidate config/ directory (auv_model.config_paths: the repo's, then an
    installed share/<pkg>/config)."""
    dirs = [Path(p) for p in os.environ.get(PROFILE_DIR_ENV, '').split(os.pathsep) if p]
    return dirs + [directory / 'vehicles' for directory in config_dirs()]


def _short(value: object, limit: int = 80) -> str:
    """repr(value) cut to `limit` characters (a hostile value may be huge or shared many
    times over by YAML aliases: reprlib stops after 2 levels)."""
    text = _SHORT.repr(value)
    return text if len(text) <= limit else text[:limit - 4] + ' ...'


def _is_file(path: Path) -> bool:
    """Path.is_file, False also for a name the OS refuses (too long, an embedded NUL)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def resolve_profile_path(name_or_path: str) -> Path:
    """A profile given by file path, or by name looked up on the profile search path."""
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml') or os.sep in name_or_path:
        if _is_file(candidate):
            return candidate
        problem = 'is not a regular file' if os.path.lexists(candidate) else 'does not exist'
        raise ProfileError(f'vehicle profile file {_short(name_or_path)} {problem}')
    searched = profile_search_path()
    for directory in searched:
        path = directory / f'{name_or_path}.yaml'
        if _is_file(path):
            return path
    available = sorted({p.stem for d in searched if d.is_dir() for p in d.glob('*.yaml')})
    raise ProfileError(f'unknown vehicle profile {_short(name_or_path)}; available: '
                       f'{available}')


def _refuse_unknown(mapping: dict, valid: list[str], what: str, valid_word: str) -> None:
    for key in mapping:
        if key not in valid:
            raise ProfileError(f'{what} {_short(key)}; {valid_word}: {valid}')


def _finite_number(value: object) -> float | None:
    """The value as a float if it is a finite real number (not a bool), else None (also for
    an integer too large for a float)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _quantity(section: dict, key: str, unit: str, what: str, source: str) -> float:
    """The finite number of `section[key]`, a {value: <number>, unit: `unit`} entry;
    ProfileError naming `what` and the key otherwise."""
    if key not in section:
        raise ProfileError(f'{source}: missing {what} {key!r} [{unit}]')
    entry = section[key]
    if not isinstance(entry, dict) or set(entry) != {'value', 'unit'}:
        raise ProfileError(f'{source}: {what} {key!r} must be {{value: <number>, '
                           f'unit: {unit!r}}}')
    value = _finite_number(entry['value'])
    if value is None:
        raise ProfileError(f'{source}: {what} {key!r} has non-numeric or non-finite '
                           f'value {_short(entry["value"])}')
    if entry['unit'] != unit:
        raise ProfileError(f'{source}: {what} {key!r} has unit '
                           f'{_short(entry["unit"])}; expected {unit!r}')
    return value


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
        value = _quantity(coefficients, key, unit, 'coefficient', source)
        if abs(value) > MAX_COEFFICIENT:
            raise ProfileError(f'{source}: coefficient {key!r} = {value:g} {unit}: |value| '
                               f'must be <= {MAX_COEFFICIENT:g}')
        values[key] = value
    for key in ('m', 'Iy', 'u'):
        if values[key] <= 0.0:
            raise ProfileError(f'{source}: coefficient {key!r} must be positive')
    if values['m'] - values['Zwdot'] < MIN_EFFECTIVE_INERTIA \
            or values['Iy'] - values['Mqdot'] < MIN_EFFECTIVE_INERTIA:
        raise ProfileError(f'{source}: coefficients Zwdot/Mqdot give a non-positive '
                           'effective mass or inertia (m - Zwdot, Iy - Mqdot must be >= '
                           f'{MIN_EFFECTIVE_INERTIA:g})')
    name = data['profile']
    if not isinstance(name, str) or not name or not name.isprintable():
        raise ProfileError(f'{source}: key profile must be a non-empty string of printable '
                           'characters')
    description = data.get('description', '')
    if not isinstance(description, str):
        raise ProfileError(f'{source}: key description must be a string')
    max_depth = DEFAULT_MAX_DEPTH
    if 'max_depth' in data:
        entry = data['max_depth']
        depth = _finite_number(entry.get('value')) if isinstance(entry, dict) else None
        if depth is None or set(entry) != {'value', 'unit'} or entry['unit'] != 'm' \
                or not 0.0 < depth < 12_000.0:
            raise ProfileError(f'{source}: key max_depth must be {{value: <number in (0, '
                               f"12000)>, unit: 'm'}}")
        max_depth = depth
    actuator = _parse_actuator(data['actuator'], source) if 'actuator' in data \
        else IDEAL_ACTUATOR
    return VehicleProfile(name=name, description=description, max_depth=max_depth,
                          actuator=actuator, **values)


def _parse_actuator(section: Any, source: str) -> ActuatorSpec:
    """The ActuatorSpec of a profile's `actuator` section (module docstring); ProfileError
    naming the field otherwise."""
    if not isinstance(section, dict):
        raise ProfileError(f'{source}: key actuator must be a mapping with keys '
                           f'{list(ACTUATOR_UNITS)}')
    _refuse_unknown(section, list(ACTUATOR_UNITS), f'{source}: unknown actuator key', 'known')
    values = {key: _quantity(section, key, unit, 'actuator key', source)
              for key, unit in ACTUATOR_UNITS.items()}
    checks = (('angle_limit', 0.0 < values['angle_limit'] <= math.pi / 2, 'in (0, pi/2] rad'),
              ('rate_limit', values['rate_limit'] > 0.0, '> 0 rad/s'),
              ('time_constant', values['time_constant'] >= 0.0, '>= 0 s'))
    for key, valid, bound in checks:
        if not valid:
            raise ProfileError(f'{source}: actuator key {key!r} = {values[key]:g} '
                               f'{ACTUATOR_UNITS[key]}: must be {bound}')
    return ActuatorSpec(**values)


def parse_yaml_text(text: str, source: str, what: str, max_depth: int) -> Any:
    """The YAML document of `text` if it nests at most `max_depth` mappings and lists
    (counted on libyaml's events, before a document is built); ValueError naming `source`
    (and `what` it should be) otherwise."""
    try:
        depth = 0
        for event in yaml.parse(text, Loader=_LOADER):
            if isinstance(event, _OPENING):
                depth += 1
                if depth > max_depth:
                    raise ValueError(f'{source}: nested deeper than {max_depth} levels (line '
                                     f'{event.start_mark.line + 1}); a {what} has fewer')
            elif isinstance(event, _CLOSING):
                depth -= 1
        return yaml.load(text, Loader=_LOADER)
    except yaml.YAMLError as exc:
        reason = ' '.join(str(exc).split())
        raise ValueError(f'{source}: not valid YAML: {reason}') from exc


def read_yaml_file(path: Path, what: str, max_bytes: int, max_depth: int) -> Any:
    """The parsed YAML document of a file, read within limits (module docstring): at most
    `max_bytes`, UTF-8, at most `max_depth` nested mappings and lists (parse_yaml_text);
    ValueError naming the file (as `what`) and the limit otherwise. Shared with the nodes'
    params-file check and auv_bag's metadata.yaml."""
    try:
        with open(path, 'rb') as handle:
            raw = handle.read(max_bytes + 1)
    except OSError as exc:
        raise ValueError(f'{path}: cannot read the {what} ({exc.strerror or exc})') from exc
    if len(raw) > max_bytes:
        raise ValueError(f'{path}: larger than {max_bytes} bytes; a {what} is a short YAML '
                         'file')
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ValueError(f'{path}: not UTF-8 text (byte {exc.start}); a {what} is a YAML '
                         'file') from exc
    return parse_yaml_text(text, str(path), what, max_depth)


def load_profile(name_or_path: str) -> VehicleProfile:
    """Load a vehicle profile by name (e.g. 'remus_thesis') or by YAML file path; every
    problem is a ProfileError (read_yaml_file, parse_profile)."""
    path = resolve_profile_path(name_or_path)
    try:
        document = read_yaml_file(path, 'vehicle profile', MAX_PROFILE_BYTES, MAX_PROFILE_DEPTH)
    except ValueError as exc:
        raise ProfileError(str(exc)) from exc
    return parse_profile(document, str(path))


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
