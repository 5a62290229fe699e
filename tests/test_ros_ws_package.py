"""ROS-free checks of the colcon/ament_python package in ros_ws/src/auv_diving_control: it must
stay in step with pyproject.toml (version, console scripts) and its symlinks must resolve to
the top-level packages (one copy of the code). Parses files only; runs nothing."""

from __future__ import annotations

import ast
import configparser
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE_NAME = 'auv_diving_control'
PACKAGE = REPO / 'ros_ws' / 'src' / PACKAGE_NAME
LINKED = ('auv_model', 'auv_sim_node', 'auv_observer_node', 'auv_controller_node', 'auv_tools',
          'config')
EXEC_DEPENDS = {'rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'rosgraph_msgs',
                'diagnostic_msgs', 'rcl_interfaces', 'python3-numpy', 'python3-scipy',
                'python3-yaml'}


def _pyproject() -> tuple[str, dict[str, str]]:
    """(version, [project.scripts]) of pyproject.toml (tomllib; on 3.10 pip's vendored tomli)."""
    try:
        import tomllib
    except ImportError:                                   # Python 3.10
        from pip._vendor import tomli as tomllib
    data = tomllib.loads((REPO / 'pyproject.toml').read_text())
    return data['project']['version'], dict(data['project'].get('scripts', {}))


def _setup_call() -> ast.Call:
    tree = ast.parse((PACKAGE / 'setup.py').read_text())
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, 'id', getattr(node.func, 'attr', None)) == 'setup']
    assert len(calls) == 1, 'setup.py must call setup() exactly once'
    return calls[0]


def _setup_keyword(name: str):
    for keyword in _setup_call().keywords:
        if keyword.arg == name:
            return keyword.value
    raise AssertionError(f'setup() in setup.py has no {name}= argument')


@pytest.fixture(scope='module')
def package_xml() -> ET.Element:
    return ET.parse(PACKAGE / 'package.xml').getroot()


def test_package_xml_format_name_and_build_type(package_xml):
    assert package_xml.tag == 'package'
    assert package_xml.get('format') == '3'
    assert package_xml.findtext('name') == PACKAGE_NAME
    assert package_xml.findtext('license') == 'Apache-2.0'
    assert package_xml.find('maintainer').get('email')
    assert package_xml.findtext('export/build_type') == 'ament_python'


def test_package_xml_dependencies(package_xml):
    exec_depends = {e.text for e in package_xml.findall('exec_depend')}
    assert EXEC_DEPENDS <= exec_depends, f'missing exec_depend: {EXEC_DEPENDS - exec_depends}'
    assert 'python3-pytest' in {e.text for e in package_xml.findall('test_depend')}


def test_versions_match_pyproject(package_xml):
    version, _ = _pyproject()
    assert package_xml.findtext('version') == version
    assert ast.literal_eval(_setup_keyword('version')) == version


def test_setup_name_matches_package_xml(package_xml):
    name = _setup_keyword('name')
    if isinstance(name, ast.Name):  # name=package_name: use the module-level assignment
        tree = ast.parse((PACKAGE / 'setup.py').read_text())
        values = [ast.literal_eval(node.value) for node in tree.body
                  if isinstance(node, ast.Assign)
                  and any(getattr(t, 'id', None) == name.id for t in node.targets)]
        assert values, f'setup.py does not assign {name.id}'
        name_value = values[-1]
    else:
        name_value = ast.literal_eval(name)
    assert name_value == package_xml.findtext('name') == PACKAGE_NAME


def test_console_scripts_match_pyproject():
    _, scripts = _pyproject()
    entry_points = ast.literal_eval(_setup_keyword('entry_points'))
    console = {}
    for spec in entry_points['console_scripts']:
        name, _, target = spec.partition('=')
        assert name.strip() not in console, f'duplicate console script {name.strip()}'
        console[name.strip()] = target.strip()
    assert console == scripts


@pytest.mark.parametrize('name', LINKED)
def test_symlink_is_relative_and_resolves_to_top_level_directory(name):
    link = PACKAGE / name
    assert link.is_symlink(), f'{link} must be a symlink to the top-level {name}/'
    target = os.readlink(link)
    assert not os.path.isabs(target), f'{link} -> {target} must be relative'
    resolved = link.resolve()
    assert resolved == (REPO / name).resolve()
    assert resolved.is_dir(), f'{link} -> {target} does not resolve to an existing directory'


def test_resource_marker_and_setup_cfg():
    marker = PACKAGE / 'resource' / PACKAGE_NAME
    assert marker.is_file()
    assert marker.stat().st_size == 0
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(PACKAGE / 'setup.cfg')
    assert cfg['develop']['script_dir'] == f'$base/lib/{PACKAGE_NAME}'
    assert cfg['install']['install_scripts'] == f'$base/lib/{PACKAGE_NAME}'
