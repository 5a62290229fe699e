"""The suite's imports run one way (README "Layout and design"): core, then ROS helpers, then
the three nodes, then orchestration, then bag tools. Read from the source with `ast`, so a new
module is checked without being listed here."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ('auv_model', 'auv_ros', 'auv_sim_node', 'auv_observer_node', 'auv_controller_node',
            'auv_tools', 'auv_bag')
NODE_PACKAGES = ('auv_sim_node', 'auv_observer_node', 'auv_controller_node')
CORE, ROS_HELPERS, NODES, ORCHESTRATION, BAG_TOOLS = range(5)
# Modules of higher packages that are ROS-free and held to the core's rules (no ROS, only core
# imports): the lockstep loop without the nodes, and the console scripts' lazy start that the
# node packages' __init__ call (auv_ros/entry.py imports only the standard library).
ROS_FREE_TOOLS = frozenset({'auv_tools.core_loop', 'auv_tools.batch_loop', 'auv_ros.entry',
                            *(f'auv_tools.montecarlo.{name}' for name in
                              ('spec', 'draws', 'metrics', 'engine', 'report'))})
# Third-party packages that make a module a ROS module (rclpy and the message packages).
ROS_IMPORTS = {'rclpy', 'rosgraph_msgs', 'diagnostic_msgs', 'geometry_msgs', 'nav_msgs',
               'rcl_interfaces', 'sensor_msgs', 'std_msgs', 'builtin_interfaces'}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def layer(module: str) -> int:
    package = module.split('.')[0]
    if package == 'auv_model' or module in ROS_FREE_TOOLS:
        return CORE
    if package == 'auv_ros':
        return ROS_HELPERS
    if package in NODE_PACKAGES:
        return NODES if module == f'{package}.node' else CORE
    return ORCHESTRATION if package == 'auv_tools' else BAG_TOOLS


def imports(path: Path) -> set[str]:
    """Every module imported anywhere in the file (function-level and TYPE_CHECKING too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f'{node.module}.{alias.name}' for alias in node.names)
    return found


def suite_modules() -> dict[str, set[str]]:
    """{module: the suite modules it imports}."""
    files = [p for package in PACKAGES for p in sorted((ROOT / package).rglob('*.py'))]
    names = {module_name(p) for p in files}
    graph = {}
    for path in files:
        targets = {m for m in imports(path) if m in names}
        graph[module_name(path)] = targets - {module_name(path)}
    return graph


def third_party(path: Path) -> set[str]:
    return {m.split('.')[0] for m in imports(path)} - set(PACKAGES)


GRAPH = suite_modules()


def test_the_scan_sees_every_layer() -> None:
    layers = {layer(m) for m in GRAPH}
    assert layers == {CORE, ROS_HELPERS, NODES, ORCHESTRATION, BAG_TOOLS}
    assert 'auv_sim_node.node' in GRAPH and 'auv_model.command' in GRAPH
    assert ROS_FREE_TOOLS <= set(GRAPH)


@pytest.mark.parametrize('module', sorted(GRAPH))
def test_imports_run_down_the_layers(module: str) -> None:
    upward = sorted(m for m in GRAPH[module] if layer(m) > layer(module))
    assert not upward, f'{module} (layer {layer(module)}) imports higher layers: {upward}'


@pytest.mark.parametrize('module', sorted(m for m in GRAPH if layer(m) == NODES))
def test_a_node_imports_no_other_node_package(module: str) -> None:
    own = module.split('.')[0]
    others = sorted(m for m in GRAPH[module] if m.split('.')[0] in set(NODE_PACKAGES) - {own})
    assert not others, f'{module} imports another node package: {others}'


@pytest.mark.parametrize('module', sorted(m for m in GRAPH if layer(m) == CORE))
def test_the_core_imports_no_ros(module: str) -> None:
    path = ROOT / Path(*module.split('.'))
    path = path / '__init__.py' if path.is_dir() else path.with_suffix('.py')
    assert not third_party(path) & ROS_IMPORTS


def test_no_import_cycles() -> None:
    """Depth-first search for a back edge over the module graph."""
    state: dict[str, int] = {}          # 1 on the stack, 2 done

    def visit(module: str, stack: list[str]) -> None:
        state[module] = 1
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                cycle = stack[stack.index(target):] + [target]
                pytest.fail('import cycle: ' + ' -> '.join(cycle))
            if target not in state:
                visit(target, stack + [target])
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
