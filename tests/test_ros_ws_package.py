"""ROS-free checks of the colcon/ament_python package in ros_ws/src/auv_diving_control: it must
stay in step with pyproject.toml (version, console scripts, runtime dependencies) and its
symlinks must resolve to the top-level packages (one copy of the code). Every third-party
import of the suite (functions' imports and importlib.import_module of a literal name included)
and every ROS package whose messages it names by type ('pkg/msg/Type', imported at run time by
auv_bag) must be a declared dependency of both. `colcon test` runs the ROS-free tests through
the package's test/ symlink (setup.cfg). Parses files only; runs nothing (tests/
test_colcon_build.py builds the package)."""

from __future__ import annotations

import ast
import configparser
import importlib.metadata
import os
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE_NAME = 'auv_diving_control'
PACKAGE = REPO / 'ros_ws' / 'src' / PACKAGE_NAME
SUITE = ('auv_model', 'auv_ros', 'auv_sim_node', 'auv_observer_node', 'auv_controller_node',
         'auv_tools', 'auv_bag')
LINKED = (*SUITE, 'config')
PIP = 'pip'              # package.xml: in the `pip:` comment list, not an exec_depend
# Third-party import name -> (its distribution in pyproject.toml, its package.xml key).
IMPORTS = {
    'numpy': ('numpy', 'python3-numpy'),
    'scipy': ('scipy', 'python3-scipy'),
    'yaml': ('PyYAML', 'python3-yaml'),
    'matplotlib': ('matplotlib', 'python3-matplotlib'),
    'mcap': ('mcap', PIP),
    'casadi': ('casadi', PIP),
    'osqp': ('osqp', PIP),
    'pyarrow': ('pyarrow', PIP),
    'distributed': ('distributed', PIP),
    'rclpy': ('ros-rclpy', 'rclpy'),
    'ament_index_python': ('ros-ament-index-python', 'ament_index_python'),
    'builtin_interfaces': ('ros-builtin-interfaces', 'builtin_interfaces'),
    'geometry_msgs': ('ros-geometry-msgs', 'geometry_msgs'),
    'sensor_msgs': ('ros-sensor-msgs', 'sensor_msgs'),
    'nav_msgs': ('ros-nav-msgs', 'nav_msgs'),
    'rosgraph_msgs': ('ros-rosgraph-msgs', 'rosgraph_msgs'),
    'diagnostic_msgs': ('ros-diagnostic-msgs', 'diagnostic_msgs'),
    'rcl_interfaces': ('ros-rcl-interfaces', 'rcl_interfaces'),
    'std_msgs': ('ros-std-msgs', 'std_msgs'),
}
# Needed at run time though the suite does not import them: distribution -> package.xml key.
INDIRECT = {
    'zstandard': PIP,            # mcap (de)compresses the zstd chunks auv_bag writes
    'lz4': PIP,                  # mcap decompresses the lz4 chunks of other rosbag2 writers
    # rclpy loads an RMW at rclpy.init; its wheel names one only as an extra, and launching.py
    # tunes Fast DDS discovery (config/fastdds_localhost.xml).
    'ros-rmw-fastrtps-cpp': 'rmw_fastrtps_cpp',
}
# A ROS message type named in the code, as auv_bag names them ('pkg/msg/Type').
MESSAGE_TYPE = re.compile(r"""['"]([a-z][a-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)['"]""")
PLACEHOLDER_PACKAGE = 'pkg'       # 'pkg/msg/Type' in docstrings


def _pyproject_data() -> dict:
    """pyproject.toml, parsed (tomllib; on 3.10 pip's vendored tomli)."""
    try:
        import tomllib
    except ImportError:                                   # Python 3.10
        from pip._vendor import tomli as tomllib
    return tomllib.loads((REPO / 'pyproject.toml').read_text())


def _pyproject() -> tuple[str, dict[str, str]]:
    """(version, [project.scripts]) of pyproject.toml."""
    data = _pyproject_data()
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


def _normalized(name: str) -> str:
    """A distribution name as PEP 503 compares them."""
    return re.sub(r'[-_.]+', '-', name).lower()


def _requirement_name(requirement: str) -> str:
    return _normalized(re.split(r'[\s<>=!~;\[(]', requirement, maxsplit=1)[0])


def _suite_files() -> list[Path]:
    return [path for package in SUITE for path in sorted((REPO / package).rglob('*.py'))]


def _imported_names(node: ast.AST) -> list[str]:
    """The modules an AST node imports: `import a.b`, `from a import b` (absolute), and
    `importlib.import_module('a.b')` / `__import__('a')` with a literal name."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom):
        return [node.module] if node.level == 0 and node.module else []
    if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
            and isinstance(node.args[0].value, str) \
            and getattr(node.func, 'attr', getattr(node.func, 'id', None)) in (
                'import_module', '__import__') and not node.args[0].value.startswith('.'):
        return [node.args[0].value]
    return []


def _third_party_imports() -> dict[str, set[str]]:
    """Top-level names of the absolute imports in the suite's packages (module level, in
    functions, importlib with a literal name) that are neither the standard library nor the
    suite itself -> the files importing them."""
    found: dict[str, set[str]] = {}
    for path in _suite_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = _imported_names(node)
            for top in {name.split('.')[0] for name in names}:
                if top not in sys.stdlib_module_names and top not in SUITE:
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def test_imports_are_found_in_functions_and_through_importlib():
    """The import scanner sees what the suite's layout uses: imports inside functions and a
    module imported by name (a scanner that misses them would let a dependency go undeclared)."""
    tree = ast.parse('def f():\n    import casadi\n    from osqp import OSQP\n'
                     'importlib.import_module("mcap.reader")\n__import__("lz4")\n'
                     'importlib.import_module(".relative", "auv_bag")\n')
    names = [name for node in ast.walk(tree) for name in _imported_names(node)]
    assert sorted(names) == ['casadi', 'lz4', 'mcap.reader', 'osqp']


def _message_types() -> dict[str, set[str]]:
    """'pkg/msg/Type' named in the suite's code -> the files naming it."""
    found: dict[str, set[str]] = {}
    for path in _suite_files():
        for package, name in MESSAGE_TYPE.findall(path.read_text()):
            if package == PLACEHOLDER_PACKAGE:
                continue
            found.setdefault(f'{package}/msg/{name}', set()).add(str(path.relative_to(REPO)))
    return found


def test_message_packages_named_in_the_code_are_declared_with_their_dependencies(package_xml):
    """auv_bag imports message classes by type name (importlib) and reads their .msg files:
    the package of every type the code names, and of every type nested in it (the schema
    auv_bag writes), is a declared dependency (pyproject.toml and package.xml)."""
    from auv_bag.definitions import schema_text
    types = _message_types()
    # Among them the suite's own topics (2026-12-16: 9 types named in 7 packages, 8 with the
    # nested types' builtin_interfaces).
    assert {'sensor_msgs/msg/Imu', 'nav_msgs/msg/Odometry', 'geometry_msgs/msg/PointStamped',
            'diagnostic_msgs/msg/DiagnosticArray', 'rosgraph_msgs/msg/Clock'} <= set(types)
    packages: dict[str, set[str]] = {}
    for type_name, files in types.items():
        nested = re.findall(r'^MSG: ([a-z0-9_]+)/', schema_text(type_name), re.MULTILINE)
        for package in {type_name.split('/')[0], *nested}:
            packages.setdefault(package, set()).update(files)
    assert {'std_msgs', 'builtin_interfaces'} <= set(packages)   # Header, Time
    exec_depends, _ = _package_xml_keys(package_xml)
    declared = {_requirement_name(r) for r in _pyproject_data()['project']['dependencies']}
    for package, files in sorted(packages.items()):
        assert package in exec_depends, f'no <exec_depend>{package}</exec_depend> ({files})'
        distribution = _normalized(f'ros-{package}')
        assert distribution in declared, f'pyproject.toml misses {distribution} ({files})'


@pytest.fixture(scope='module')
def package_xml() -> ET.Element:
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    return ET.parse(PACKAGE / 'package.xml', parser).getroot()


def _package_xml_keys(package_xml: ET.Element) -> tuple[set[str], set[str]]:
    """(exec_depend keys, the names of the `pip:` list in a comment)."""
    exec_depends = {e.text.strip() for e in package_xml.findall('exec_depend')}
    pip = set()
    for comment in (c for c in package_xml if c.tag is ET.Comment):
        for line in comment.text.splitlines():
            if line.strip().startswith('pip:'):
                pip |= set(line.split(':', 1)[1].split())
    return exec_depends, pip


def test_package_xml_format_name_and_build_type(package_xml):
    assert package_xml.tag == 'package'
    assert package_xml.get('format') == '3'
    assert package_xml.findtext('name') == PACKAGE_NAME
    assert package_xml.findtext('license') == 'Apache-2.0'
    assert package_xml.find('maintainer').get('email')
    assert package_xml.findtext('export/build_type') == 'ament_python'


def test_package_xml_dependencies(package_xml):
    exec_depends, _ = _package_xml_keys(package_xml)
    wanted = ({key for _, key in IMPORTS.values() if key != PIP}
              | {key for key in INDIRECT.values() if key != PIP})
    assert wanted <= exec_depends, f'missing exec_depend: {wanted - exec_depends}'
    assert 'python3-pytest' in {e.text for e in package_xml.findall('test_depend')}


def test_import_table_is_complete():
    """Every third-party import of the suite has a row in IMPORTS, and every row is used."""
    found = _third_party_imports()
    missing = {name: sorted(files) for name, files in found.items() if name not in IMPORTS}
    assert not missing, ('imports without a row in IMPORTS (add the distribution and key, and '
                         f'declare them in pyproject.toml and package.xml): {missing}')
    stale = sorted(set(IMPORTS) - set(found))
    assert not stale, f'rows of IMPORTS for names no longer imported: {stale}'


def test_import_table_names_the_installed_distributions():
    """The distribution of each row is the one that provides that import in this venv."""
    provided = importlib.metadata.packages_distributions()
    for name, (distribution, _) in IMPORTS.items():
        providers = {_normalized(d) for d in provided.get(name, [])}
        assert _normalized(distribution) in providers, (
            f'import {name} comes from {sorted(providers)}, not {distribution}')
    for distribution in INDIRECT:
        assert importlib.metadata.version(distribution)


def test_runtime_dependencies_declared_in_pyproject_and_locked():
    declared = [_requirement_name(r) for r in _pyproject_data()['project']['dependencies']]
    assert len(declared) == len(set(declared)), f'duplicate dependencies: {declared}'
    wanted = {_normalized(d) for d, _ in IMPORTS.values()} | {_normalized(d) for d in INDIRECT}
    assert set(declared) == wanted, (f'pyproject.toml misses {sorted(wanted - set(declared))}, '
                                     f'declares unused {sorted(set(declared) - wanted)}')
    locked = {_requirement_name(line) for line in
              (REPO / 'requirements.lock').read_text().splitlines()
              if re.match(r'^[A-Za-z0-9]', line)}
    assert wanted <= locked, f'not pinned in requirements.lock: {sorted(wanted - locked)}'


def test_runtime_dependencies_declared_in_package_xml(package_xml):
    exec_depends, pip = _package_xml_keys(package_xml)
    for name, (distribution, key) in IMPORTS.items():
        if key == PIP:
            assert distribution in pip, f'{distribution} (import {name}) not in the pip list'
        else:
            assert key in exec_depends, f'no <exec_depend>{key}</exec_depend> for import {name}'
    for distribution, key in INDIRECT.items():
        assert (distribution in pip) if key == PIP else (key in exec_depends), distribution
    assert not pip & exec_depends, 'a dependency is both an exec_depend and pip-installed'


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


def test_colcon_test_runs_the_ros_free_tests_of_the_repository():
    """`colcon test` runs pytest in the package directory: setup.cfg's [tool:pytest] points it
    at test/, a relative symlink to the repository's tests/, and deselects the ROS tests (the
    15 min of DDS runs stay with `make test`); the suite's markers and warning filters are the
    same as pyproject.toml's."""
    link = PACKAGE / 'test'
    assert link.is_symlink() and not os.path.isabs(os.readlink(link))
    assert link.resolve() == (REPO / 'tests').resolve()
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(PACKAGE / 'setup.cfg')
    section = cfg['tool:pytest']
    assert section['testpaths'].split() == ['test']
    assert re.search(r"""-m\s+(["'])not ros\1""", section['addopts']), section['addopts']
    suite = _pyproject_data()['tool']['pytest']['ini_options']

    def lines(key: str) -> list[str]:
        return [line.strip() for line in section[key].splitlines() if line.strip()]
    assert lines('markers') == suite['markers']
    assert lines('filterwarnings') == suite['filterwarnings']
