"""Property-based fuzzing of vehicle-profile loading (hypothesis, seeded by tests/conftest.py):
random YAML documents (random nesting, keys and values: NaN, inf, huge integers, strings,
bools, nulls), random text and bytes, and valid profiles with one field broken go through
`parse_profile` and `load_profile`. Each gives a VehicleProfile that satisfies the documented
invariants or a ProfileError, never another exception."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_model.actuator import ActuatorSpec
from auv_model.profiles import (ACTUATOR_UNITS, COEFFICIENT_UNITS, MAX_COEFFICIENT,
                                MIN_EFFECTIVE_INERTIA, ProfileError, VehicleProfile,
                                load_profile, parse_profile)

VALID = yaml.safe_load((Path(__file__).resolve().parent.parent / 'config' / 'vehicles'
                        / 'remus_thesis.yaml').read_text())

SCALARS = st.one_of(
    st.none(), st.booleans(),
    st.integers(), st.integers(min_value=10 ** 300, max_value=10 ** 400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 1e12, 1e13, MIN_EFFECTIVE_INERTIA]),
    st.text(max_size=40),
    st.sampled_from(['kg', 'm', 'N/rad', 'value', 'unit', 'coefficients', '.nan',
                     *ACTUATOR_UNITS.values()]))
KEYS = st.one_of(st.sampled_from(['profile', 'description', 'coefficients', 'max_depth',
                                  'actuator', 'value', 'unit', *COEFFICIENT_UNITS,
                                  *ACTUATOR_UNITS]),
                 st.text(max_size=12), st.integers(), st.booleans(), st.none())
DOCUMENTS = st.recursive(
    SCALARS, lambda children: st.one_of(st.lists(children, max_size=5),
                                        st.dictionaries(KEYS, children, max_size=5)),
    max_leaves=30)


def check(result: VehicleProfile) -> None:
    """The invariants of an accepted profile (auv_model.profiles docstring)."""
    assert isinstance(result, VehicleProfile)
    assert isinstance(result.name, str) and result.name and result.name.isprintable()
    values = {key: getattr(result, key) for key in COEFFICIENT_UNITS}
    assert all(math.isfinite(v) and abs(v) <= MAX_COEFFICIENT for v in values.values())
    assert values['m'] > 0 and values['Iy'] > 0 and values['u'] > 0
    assert values['m'] - values['Zwdot'] >= MIN_EFFECTIVE_INERTIA
    assert values['Iy'] - values['Mqdot'] >= MIN_EFFECTIVE_INERTIA
    assert 0.0 < result.max_depth < 12_000.0
    actuator = result.actuator
    assert isinstance(actuator, ActuatorSpec)
    if not actuator.ideal:                    # a stated actuator section
        assert 0.0 < actuator.angle_limit <= math.pi / 2
        assert 0.0 < actuator.rate_limit < math.inf
        assert 0.0 <= actuator.time_constant < math.inf


def outcome(load, source) -> VehicleProfile | None:
    """`load(source)`'s profile (invariants checked), or None for a ProfileError; any other
    exception fails the example."""
    try:
        result = load(source)
    except ProfileError:
        return None
    check(result)
    return result


@pytest.fixture(scope='module')
def profile_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One file the examples overwrite (hypothesis reruns a test body, not its fixtures)."""
    return tmp_path_factory.mktemp('fuzz_profiles') / 'vehicle.yaml'


def test_the_valid_document_loads():
    assert outcome(parse_profile, copy.deepcopy(VALID)).name == 'remus_thesis'


@settings(max_examples=200)
@given(DOCUMENTS)
def test_a_random_document_is_a_profile_or_a_profile_error(document: Any):
    outcome(parse_profile, document)


@settings(max_examples=150)
@given(DOCUMENTS)
def test_a_random_yaml_file_is_a_profile_or_a_profile_error(profile_file: Path,
                                                            document: Any):
    profile_file.write_text(yaml.safe_dump(document))
    outcome(load_profile, str(profile_file))


@settings(max_examples=150)
@given(st.one_of(st.binary(max_size=300),
                 st.text(st.characters(blacklist_categories=('Cs',)), max_size=300)
                 .map(lambda text: text.encode('utf-8'))))
def test_random_bytes_are_a_profile_error(profile_file: Path, content: bytes):
    profile_file.write_bytes(content)
    assert outcome(load_profile, str(profile_file)) is None


def _paths(document: dict) -> list[tuple]:
    """Every key path of the valid document: top keys, coefficients and actuator fields, their
    value and unit entries."""
    paths: list[tuple] = [(key,) for key in document]
    for section in ('coefficients', 'actuator'):
        paths += [(section, key) for key in document[section]]
        paths += [(section, key, field) for key in document[section]
                  for field in ('value', 'unit')]
    paths += [('max_depth', 'value'), ('max_depth', 'unit')]
    return paths


PATHS = _paths(VALID)


@settings(max_examples=200)
@given(st.sampled_from(PATHS), st.sampled_from(['replace', 'delete', 'add', 'nest']),
       DOCUMENTS, KEYS, st.integers(min_value=1, max_value=6))
def test_a_valid_profile_with_one_field_broken(profile_file: Path, path: tuple, how: str,
                                               value: Any, key: Any, levels: int):
    """Replaced by a random value, deleted, a random key added beside it, or wrapped in
    `levels` lists; parsed directly and from a file, with the same verdict."""
    document = copy.deepcopy(VALID)
    parent = document
    for step in path[:-1]:
        parent = parent[step]
    if how == 'replace':
        parent[path[-1]] = value
    elif how == 'delete':
        del parent[path[-1]]
    elif how == 'add':
        parent[key] = value
    else:
        for _ in range(levels):
            parent[path[-1]] = [parent[path[-1]]]
    accepted = outcome(parse_profile, document)
    profile_file.write_text(yaml.safe_dump(document))
    assert (outcome(load_profile, str(profile_file)) is None) == (accepted is None)


@settings(max_examples=60)
@given(st.integers(min_value=0, max_value=2000), st.sampled_from(['flow', 'block']))
def test_a_deeply_nested_file_is_a_profile_error(profile_file: Path, depth: int, style: str):
    """Up to 2000 levels (a 10^5-level document is beyond the size limit: test_core_profiles);
    the largest documents here are 2 MB of block mappings."""
    if style == 'flow':
        text = 'coefficients: ' + '[' * depth + ']' * depth + '\n'
    else:
        text = 'coefficients:\n' + ''.join(' ' * (i + 1) + 'm:\n' for i in range(depth))
    profile_file.write_text(text)
    assert outcome(load_profile, str(profile_file)) is None
