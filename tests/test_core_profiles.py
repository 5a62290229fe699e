"""Vehicle profiles (thesis Appendix A.1): shipped files load; malformed files are rejected with
a ProfileError that names the offending key; hostile files (binary, huge, deeply nested, alias
bombs, paths the OS refuses) and values beyond the documented bounds too (random documents:
test_fuzz_profiles)."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from auv_model.actuator import IDEAL_ACTUATOR, ActuatorSpec
from auv_model.model import DivingPlaneModel
from auv_model.profiles import (ACTUATOR_UNITS, COEFFICIENT_UNITS, HYDRODYNAMIC_COEFFICIENTS,
                                MAX_COEFFICIENT, MAX_PROFILE_BYTES, MAX_PROFILE_DEPTH,
                                MIN_EFFECTIVE_INERTIA, PROFILE_DIR_ENV, ProfileError,
                                VehicleProfile, load_profile)

SHIPPED = ('remus_thesis', 'remus_min_phase')


@pytest.fixture(autouse=True)
def _no_profile_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only the repository's profiles, whatever the environment says."""
    monkeypatch.delenv(PROFILE_DIR_ENV, raising=False)


def _document() -> dict[str, Any]:
    """A valid profile document (the thesis A.1 values with the chapter 3 signs)."""
    values = {'m': 30.48, 'Iy': 3.45, 'u': 2.0, 'Zw': -66.6, 'Zq': -9.67, 'Zwdot': -35.5,
              'Xudot': -0.93, 'Mw': 30.7, 'Mq': -6.87, 'Mqdot': -4.88, 'Zuud': -6.15,
              'Muud': -6.15}
    return {'profile': 'test_vehicle', 'description': 'a test',
            'coefficients': {k: {'value': v, 'unit': COEFFICIENT_UNITS[k]}
                             for k, v in values.items()}}


def _write(tmp_path: Path, document: Any, name: str = 'vehicle.yaml') -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_profiles_load(name: str) -> None:
    profile = load_profile(name)
    assert isinstance(profile, VehicleProfile)
    assert profile.name == name
    # Appendix A.1 magnitudes shared by both profiles.
    assert (profile.m, profile.Iy, profile.u) == (30.48, 3.45, 2.0)
    assert (profile.Zq, profile.Mq, profile.Zuud) == (-9.67, -6.87, -6.15)


def test_shipped_profiles_differ_only_in_muud() -> None:
    thesis, min_phase = (load_profile(n) for n in SHIPPED)
    for key in COEFFICIENT_UNITS:
        if key != 'Muud':
            assert getattr(thesis, key) == getattr(min_phase, key), key
    assert thesis.Muud == -6.15 and min_phase.Muud == 6.15    # notes section 2


def test_valid_temp_profile_loads(tmp_path: Path) -> None:
    profile = load_profile(str(_write(tmp_path, _document())))
    assert profile.name == 'test_vehicle'
    assert profile.Mw == 30.7


def _mutated(change) -> dict[str, Any]:
    document = copy.deepcopy(_document())
    change(document)
    return document


def _set_value(key: str, value: Any):
    def change(doc: dict[str, Any]) -> None:
        doc['coefficients'][key]['value'] = value
    return change


@pytest.mark.parametrize('change, key', [
    pytest.param(lambda d: d.update(colour='yellow'), 'colour', id='unknown-top-level-key'),
    pytest.param(lambda d: d['coefficients'].update(Kp={'value': 1.0, 'unit': 'kg'}), 'Kp',
                 id='unknown-coefficient'),
    pytest.param(lambda d: d['coefficients'].pop('Mqdot'), 'Mqdot', id='missing-coefficient'),
    pytest.param(_set_value('Zw', 'heavy'), 'Zw', id='non-numeric'),
    pytest.param(_set_value('Mw', None), 'Mw', id='null-value'),
    pytest.param(_set_value('Zuud', True), 'Zuud', id='bool-value'),
    pytest.param(_set_value('Iy', float('nan')), 'Iy', id='nan-value'),
    pytest.param(lambda d: d['coefficients']['Zq'].update(unit='lb ft/s'), 'Zq',
                 id='wrong-unit'),
    pytest.param(lambda d: d['coefficients'].update(Mq=-6.87), 'Mq', id='bare-number'),
    pytest.param(lambda d: d.pop('coefficients'), 'coefficients', id='missing-coefficients'),
    pytest.param(lambda d: d.pop('profile'), 'profile', id='missing-profile-name'),
    pytest.param(_set_value('u', -2.0), 'u', id='non-positive-speed'),
])
def test_bad_profile_names_the_key(tmp_path: Path, change, key: str) -> None:
    path = _write(tmp_path, _mutated(change))
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    assert repr(key) in str(info.value), str(info.value)


def test_wrong_unit_message_names_the_expected_unit(tmp_path: Path) -> None:
    path = _write(tmp_path, _mutated(
        lambda d: d['coefficients']['Muud'].update(unit='N/rad')))
    with pytest.raises(ProfileError, match="'Muud'") as info:
        load_profile(str(path))
    assert repr(COEFFICIENT_UNITS['Muud']) in str(info.value)


def test_not_a_mapping_and_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(ProfileError):
        load_profile(str(_write(tmp_path, [1, 2, 3])))
    broken = tmp_path / 'broken.yaml'
    broken.write_text('coefficients: {m: [unclosed\n')
    with pytest.raises(ProfileError, match='YAML'):
        load_profile(str(broken))


def test_missing_file_is_a_profile_error(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match='does not exist'):
        load_profile(str(tmp_path / 'absent.yaml'))


def test_unknown_profile_name_lists_available() -> None:
    with pytest.raises(ProfileError) as info:
        load_profile('no_such_vehicle')
    message = str(info.value)
    assert 'no_such_vehicle' in message
    for name in SHIPPED:
        assert name in message, message


def test_profile_path_env_is_searched(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _write(tmp_path, _document(), 'test_vehicle.yaml')
    monkeypatch.setenv(PROFILE_DIR_ENV, str(tmp_path))
    assert load_profile('test_vehicle').name == 'test_vehicle'


def test_scaled_multiplies_and_rejects_unknown_names() -> None:
    base = load_profile('remus_thesis')
    scaled = base.scaled({'Zw': 1.2, 'Muud': 0.5})
    assert scaled.Zw == pytest.approx(base.Zw * 1.2)
    assert scaled.Muud == pytest.approx(base.Muud * 0.5)
    for key in COEFFICIENT_UNITS:
        if key not in ('Zw', 'Muud'):
            assert getattr(scaled, key) == getattr(base, key), key
    assert base.Zw == -66.6, 'scaled() must not change the original'
    assert set(HYDRODYNAMIC_COEFFICIENTS) == set(COEFFICIENT_UNITS) - {'m', 'Iy', 'u'}
    for bad in ('m', 'Kp'):
        with pytest.raises(ProfileError, match=bad):
            base.scaled({bad: 1.1})


# --- hostile files: refused before YAML builds them, each a ProfileError naming the file ----

def _written(tmp_path: Path, content: str | bytes, name: str = 'hostile.yaml') -> str:
    path = tmp_path / name
    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    return str(path)


@pytest.mark.parametrize('content, reason', [
    pytest.param(b'\xff\xfe\x00profile: x\n', 'not UTF-8 text (byte 0)', id='binary'),
    pytest.param('profile: x\n#' + '#' * MAX_PROFILE_BYTES, f'larger than {MAX_PROFILE_BYTES}',
                 id='larger-than-the-limit'),
    pytest.param('[' * 100_000 + ']' * 100_000, 'larger than', id='nested-1e5-levels'),
    pytest.param('[' * 30_000 + ']' * 30_000, 'exceeded maximum nesting depth',
                 id='nested-flow-within-the-size-limit'),
    pytest.param(''.join(' ' * i + 'a:\n' for i in range(MAX_PROFILE_DEPTH + 1)) + ' ' * 9 + '1',
                 f'nested deeper than {MAX_PROFILE_DEPTH} levels (line {MAX_PROFILE_DEPTH + 1})',
                 id='nested-block-one-level-too-deep'),
    pytest.param('a: 1\n---\nb: 2\n', 'not valid YAML', id='two-documents'),
    pytest.param('a: !!python/object:os.system 1\n', 'not valid YAML', id='python-tag'),
    pytest.param('a: \x01\n', 'not valid YAML', id='control-character'),
])
def test_a_hostile_file_is_refused_with_the_reason(tmp_path: Path, content, reason: str) -> None:
    path = _written(tmp_path, content)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert str(info.value).startswith(f'{path}: ') and reason in str(info.value), info.value


def test_the_depth_limit_admits_a_profile_nested_to_it(tmp_path: Path) -> None:
    # The limit counts mappings and lists: a profile has 3; 8 levels still parse (and are then
    # refused for their content, not their depth).
    text = ''.join(' ' * i + 'a:\n' for i in range(MAX_PROFILE_DEPTH)) + ' ' * 8 + '1'
    with pytest.raises(ProfileError, match="unknown key 'a'"):
        load_profile(_written(tmp_path, text))


def test_aliases_are_not_expanded_into_messages(tmp_path: Path) -> None:
    """A billion-laughs value (lists of 9 aliases of the list before, 9 levels: 9^9 elements
    if walked) stays shared; its refusal quotes a few dozen characters of it."""
    laughs = ['&l0 [1, 2, 3, 4, 5, 6, 7, 8, 9]'] + [
        f'&l{i} [' + ', '.join([f'*l{i - 1}'] * 9) + ']' for i in range(1, 9)]
    text = yaml.safe_dump(_document()).replace('value: 30.48', f'value: [{", ".join(laughs)}]')
    assert text.count('*l7') == 9
    with pytest.raises(ProfileError) as info:
        load_profile(_written(tmp_path, text))
    message = str(info.value)
    assert "coefficient 'm' has non-numeric" in message
    assert len(message) < 200 + len(str(tmp_path)), message[:400]


@pytest.mark.parametrize('change, message', [
    pytest.param(_set_value('m', 10 ** 400), "coefficient 'm' has non-numeric or non-finite",
                 id='integer-beyond-a-float'),
    pytest.param(_set_value('Zw', -1e13), "coefficient 'Zw' = -1e+13 kg/s: |value| must be <=",
                 id='beyond-the-magnitude-bound'),
    pytest.param(_set_value('Zwdot', 30.48 - 1e-9), 'effective mass or inertia',
                 id='effective-mass-below-the-floor'),
    pytest.param(lambda d: d.update(profile='remus\nthesis'), 'printable',
                 id='name-with-a-control-character'),
    pytest.param(lambda d: d.update(max_depth={'value': 10 ** 400, 'unit': 'm'}), 'max_depth',
                 id='max-depth-integer-beyond-a-float'),
    pytest.param(lambda d: d.update(max_depth={'value': float('nan'), 'unit': 'm'}),
                 'max_depth', id='max-depth-nan'),
])
def test_a_value_beyond_the_documented_bounds_is_refused(tmp_path: Path, change,
                                                         message: str) -> None:
    with pytest.raises(ProfileError) as info:
        load_profile(str(_write(tmp_path, _mutated(change))))
    assert message in str(info.value), str(info.value)


def test_values_at_the_bounds_are_accepted(tmp_path: Path) -> None:
    document = _mutated(_set_value('Zw', -MAX_COEFFICIENT))
    document['coefficients']['Zwdot']['value'] = 30.48 - 2 * MIN_EFFECTIVE_INERTIA
    profile = load_profile(str(_write(tmp_path, document)))
    assert profile.Zw == -MAX_COEFFICIENT
    assert profile.m - profile.Zwdot >= MIN_EFFECTIVE_INERTIA


@pytest.mark.parametrize('name, reason', [
    pytest.param('a' * 300 + '.yaml', 'does not exist', id='name-too-long-for-the-os'),
    pytest.param('remus\x00thesis.yaml', 'does not exist', id='embedded-nul'),
    pytest.param('/dev/null', 'is not a regular file', id='a-device'),
])
def test_a_path_the_os_refuses_is_a_profile_error(name: str, reason: str) -> None:
    with pytest.raises(ProfileError, match=reason):
        load_profile(name)


def test_a_directory_is_not_a_profile(tmp_path: Path) -> None:
    (tmp_path / 'dir.yaml').mkdir()
    with pytest.raises(ProfileError, match='is not a regular file'):
        load_profile(str(tmp_path / 'dir.yaml'))


# --- the stern-plane actuator section (issue 10) ---------------------------------------------

REMUS_100_FIN = ActuatorSpec(angle_limit=0.2374, rate_limit=0.5, time_constant=0.1)


def _actuator_document(**overrides: Any) -> dict[str, Any]:
    """The valid test document with an actuator section (REMUS 100 values unless overridden;
    None drops a field)."""
    values = {'angle_limit': 0.2374, 'rate_limit': 0.5, 'time_constant': 0.1, **overrides}
    document = _document()
    document['actuator'] = {k: {'value': v, 'unit': ACTUATOR_UNITS[k]}
                            for k, v in values.items() if v is not None}
    return document


@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_profiles_carry_the_remus_100_fin(name: str) -> None:
    profile = load_profile(name)
    assert profile.actuator == REMUS_100_FIN
    assert DivingPlaneModel.from_profile(profile).actuator == REMUS_100_FIN
    assert profile.scaled({'Zw': 1.2, 'Muud': 0.5}).actuator == REMUS_100_FIN


def test_a_profile_without_an_actuator_has_the_ideal_one(tmp_path: Path) -> None:
    profile = load_profile(str(_write(tmp_path, _document())))
    assert profile.actuator is IDEAL_ACTUATOR and profile.actuator.ideal
    assert DivingPlaneModel.from_profile(profile).actuator.ideal


def test_an_actuator_section_loads_with_its_bounds(tmp_path: Path) -> None:
    profile = load_profile(str(_write(tmp_path, _actuator_document(
        angle_limit=math.pi / 2, rate_limit=1e-9, time_constant=0))))
    assert profile.actuator == ActuatorSpec(math.pi / 2, 1e-9, 0.0)
    assert isinstance(profile.actuator.time_constant, float)


def _set_actuator(key: str, field: str, value: Any):
    def change(doc: dict[str, Any]) -> None:
        doc['actuator'][key][field] = value
    return change


def _with_actuator(change):
    def both(doc: dict[str, Any]) -> None:
        doc.update(_actuator_document())
        change(doc)
    return both


@pytest.mark.parametrize('change, message', [
    pytest.param(lambda d: d['actuator'].update(slew={'value': 1, 'unit': 's'}),
                 "unknown actuator key 'slew'", id='unknown-field'),
    pytest.param(lambda d: d['actuator'].pop('rate_limit'), "missing actuator key 'rate_limit'",
                 id='missing-field'),
    pytest.param(_set_actuator('angle_limit', 'unit', 'deg'),
                 "actuator key 'angle_limit' has unit 'deg'; expected 'rad'", id='wrong-unit'),
    pytest.param(_set_actuator('time_constant', 'unit', 'ms'),
                 "actuator key 'time_constant' has unit 'ms'; expected 's'", id='wrong-unit-tc'),
    pytest.param(_set_actuator('rate_limit', 'value', float('inf')),
                 "actuator key 'rate_limit' has non-numeric or non-finite", id='infinite-rate'),
    pytest.param(_set_actuator('angle_limit', 'value', float('nan')),
                 "actuator key 'angle_limit' has non-numeric or non-finite", id='nan-angle'),
    pytest.param(_set_actuator('time_constant', 'value', '0.1'),
                 "actuator key 'time_constant' has non-numeric", id='string-value'),
    pytest.param(_set_actuator('rate_limit', 'value', True),
                 "actuator key 'rate_limit' has non-numeric", id='bool-value'),
    pytest.param(_set_actuator('angle_limit', 'value', 10 ** 400),
                 "actuator key 'angle_limit' has non-numeric", id='integer-beyond-a-float'),
    pytest.param(_set_actuator('angle_limit', 'value', 0.0),
                 "actuator key 'angle_limit' = 0 rad: must be in (0, pi/2]", id='zero-angle'),
    pytest.param(_set_actuator('angle_limit', 'value', -0.2374),
                 "actuator key 'angle_limit' = -0.2374 rad: must be in (0, pi/2]",
                 id='negative-angle'),
    pytest.param(_set_actuator('angle_limit', 'value', math.pi / 2 + 1e-9),
                 "actuator key 'angle_limit' = 1.5708 rad: must be in (0, pi/2]",
                 id='angle-beyond-90-deg'),
    pytest.param(_set_actuator('rate_limit', 'value', 0),
                 "actuator key 'rate_limit' = 0 rad/s: must be > 0 rad/s", id='zero-rate'),
    pytest.param(_set_actuator('time_constant', 'value', -0.1),
                 "actuator key 'time_constant' = -0.1 s: must be >= 0 s",
                 id='negative-time-constant'),
    pytest.param(lambda d: d['actuator'].update(rate_limit=0.5),
                 "actuator key 'rate_limit' must be {value: <number>, unit: 'rad/s'}",
                 id='bare-number'),
    pytest.param(lambda d: d['actuator']['angle_limit'].update(note='x'),
                 "actuator key 'angle_limit' must be {value", id='extra-entry'),
    pytest.param(lambda d: d.update(actuator=[0.2374, 0.5, 0.1]),
                 'key actuator must be a mapping', id='not-a-mapping'),
    pytest.param(lambda d: d.update(actuator=None), 'key actuator must be a mapping',
                 id='null-section'),
])
def test_a_bad_actuator_section_names_the_key(tmp_path: Path, change, message: str) -> None:
    with pytest.raises(ProfileError) as info:
        load_profile(str(_write(tmp_path, _mutated(_with_actuator(change)))))
    assert message in str(info.value), str(info.value)
