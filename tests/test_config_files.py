"""The params files in config/ and the README's parameter tables name exactly the parameters
each node declares (its PARAMETER_GROUPS), at their defaults; ROS reads the files' layout as
the declared (dotted) names, so `--params-file config/<node>.yaml` always starts the node."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from auv_controller_node import parameters as controller_parameters
from auv_controller_node.node import ControllerNode
from auv_model.params import ParamSpec, declared_parameters
from auv_observer_node import parameters as observer_parameters
from auv_observer_node.node import ObserverNode
from auv_ros.ros_params import ConfigurationError
from auv_sim_node import parameters as sim_parameters
from auv_sim_node.node import SimNode
from auv_tools.inprocess import loop
from auv_tools.launching import format_parameter

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
NODES = {
    'auv_sim': (sim_parameters.PARAMETER_GROUPS, SimNode),
    'auv_observer': (observer_parameters.PARAMETER_GROUPS, ObserverNode),
    'auv_controller': (controller_parameters.PARAMETER_GROUPS, ControllerNode),
}
ROW = re.compile(r'^\| `(?P<name>[^`]+)` \| (?P<type>[^|]+) \| `(?P<default>[^`]*)` \| '
                 r'(?P<range>[^|]*) \|')


def flatten(tree: dict, prefix: str = '') -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f'{prefix}{key}.'))
        else:
            out[prefix + key] = value
    return out


def declared(node: str) -> dict[str, ParamSpec]:
    return declared_parameters(NODES[node][0])


def readme_rows() -> dict[str, dict[str, re.Match]]:
    """node -> {parameter: its table row}, read from README.md between the markers."""
    text = (ROOT / 'README.md').read_text()
    tables = text.split('<!-- parameter tables: begin -->', 1)[1].split(
        '<!-- parameter tables: end -->', 1)[0]
    rows: dict[str, dict[str, re.Match]] = {}
    node = None
    for line in tables.splitlines():
        if re.fullmatch(r'`\w+`', line):
            node = line.strip('`')
            rows[node] = {}
        elif (match := ROW.match(line)) is not None:
            assert node is not None and match['name'] not in rows[node], line
            rows[node][match['name']] = match
    return rows


def test_the_declarations_include_every_group() -> None:
    """The envelope, reference and parameter-scale groups are declared (and so documented)."""
    assert {'envelope.max_pitch', 'reference.type', 'reference.waypoints', 'lqr.r'} \
        <= set(declared('auv_controller'))
    assert 'parameter_scale.Muud' in declared('auv_sim')
    assert {'hgo_full.eps', 'luenberger.poles'} <= set(declared('auv_observer'))


@pytest.mark.parametrize('node', NODES)
def test_params_file_has_every_declared_parameter_at_its_default(node: str) -> None:
    document = yaml.safe_load((CONFIG / f'{node}.yaml').read_text())
    assert set(document) == {f'/**/{node}'}         # the node under any namespace
    values = flatten(document[f'/**/{node}']['ros__parameters'])
    specs = declared(node)
    assert set(values) == set(specs)
    for name, value in values.items():
        assert repr(specs[name].validate(value)) == repr(specs[name].default), name


@pytest.mark.parametrize('node', NODES)
def test_readme_table_has_every_declared_parameter_with_its_default(node: str) -> None:
    rows = readme_rows()[node]
    specs = declared(node)
    assert set(rows) == set(specs)
    for name, row in rows.items():
        spec = specs[name]
        assert row['default'] == format_parameter(spec.default), name
        kind = spec.kind + ('' if spec.length is None else f'[{spec.length}]')
        assert row['type'].split() == [kind] + (['(read-only)'] if spec.read_only else []), name
        if spec.minimum is None and spec.maximum is None:
            assert row['range'].strip() == '', name
        else:
            low, high = (float(v) for v in row['range'].strip()[1:-1].split(', '))
            assert (low, high) == (-float('inf') if spec.minimum is None else spec.minimum,
                                   float('inf') if spec.maximum is None else spec.maximum), name


# Values other than the defaults, in the top level and in nested groups.
CHANGED = {
    'auv_sim': {'sensor_rate': 50.0, 'initial_state': [0.5, 0.0, 0.0, 0.0],
                'parameter_scale.Mq': 1.1},
    'auv_observer': {'publish_rate': 50.0, 'hgo_full.eps': 0.06,
                     'luenberger.poles': [-2.0, -3.0, -4.0, -5.0]},
    'auv_controller': {'stale_periods': 7, 'envelope.max_pitch': 0.9,
                       'reference.amplitude': 2.0, 'lqr.r': 2.0},
}


def _params_file(tmp_path: Path, node: str, changes: dict) -> Path:
    """config/<node>.yaml with `changes` written into its (nested) layout."""
    document = yaml.safe_load((CONFIG / f'{node}.yaml').read_text())
    for name, value in changes.items():
        *groups, key = name.split('.')
        tree = document[f'/**/{node}']['ros__parameters']
        for group in groups:
            tree = tree[group]
        assert key in tree, name
        tree[key] = value
    path = tmp_path / f'{node}.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.mark.ros
@pytest.mark.parametrize('node', NODES)
def test_node_starts_with_its_params_file(tmp_path: Path, node: str) -> None:
    """`--params-file` sets every declared parameter, nested groups as dotted names."""
    path = _params_file(tmp_path, node, CHANGED[node])
    with loop() as harness:
        started = harness.add(NODES[node][1], cli_args=['--ros-args', '--params-file',
                                                        str(path)])
        for name, spec in declared(node).items():
            expected = CHANGED[node].get(name, spec.default)
            assert started.parameters.value(name) == expected, name


@pytest.mark.ros
@pytest.mark.parametrize('node, changes, refusal', [
    ('auv_sim', {'parameter_scale.Mq': 20.0},
     'parameter_scale.Mq = 20.0: must be a finite number in [-10, 10]'),
    ('auv_observer', {'luenberger.poles': [-1.0, -2.0, -3.0]},
     'luenberger.poles = [-1.0, -2.0, -3.0]: expected 4 poles, got 3'),
    ('auv_controller', {'lqr.q_diagonal': 'ones'},
     "lqr.q_diagonal = 'ones': must be a list of 4 finite numbers"),
])
def test_node_refuses_a_params_file_value_its_declaration_does_not_allow(
        tmp_path: Path, node: str, changes: dict, refusal: str) -> None:
    path = _params_file(tmp_path, node, changes)
    with loop() as harness:
        with pytest.raises(ConfigurationError) as info:
            harness.add(NODES[node][1], cli_args=['--ros-args', '--params-file', str(path)])
    assert refusal in str(info.value)


def test_lockstep_file_only_sets_known_parameters():
    document = yaml.safe_load((CONFIG / 'lockstep.yaml').read_text())
    assert set(document) == {'/**/auv_sim', '/**/auv_observer', '/**/auv_controller'}
    assert document['/**/auv_sim']['ros__parameters'] == {'lockstep': True}
    for node in ('auv_observer', 'auv_controller'):
        assert document[f'/**/{node}']['ros__parameters'] == {'use_sim_time': True}


def test_the_fast_band_file_sets_the_vehicle_campaigns_fast_band() -> None:
    """config/mpc_fast_band.yaml sets only mpc parameters the controller declares, within
    their ranges, to the values the vehicle campaign runs as `mpc fast band`."""
    from auv_bag.campaign_spec import load_campaign

    document = yaml.safe_load((CONFIG / 'mpc_fast_band.yaml').read_text())
    assert set(document) == {'/**/auv_controller'}
    values = flatten(document['/**/auv_controller']['ros__parameters'])
    specs = declared('auv_controller')
    assert values and all(name.startswith('mpc.') and name in specs for name in values)
    assert all(specs[name].minimum <= value <= specs[name].maximum
               and value != specs[name].default for name, value in values.items())
    _, runs = load_campaign(CONFIG / 'campaigns' / 'vehicle.yaml')
    fast = [r for r in runs if r.controller_label == 'mpc fast band']
    assert fast and all({k: r.controller_params[k] for k in values} == values for r in fast)


@pytest.mark.ros
@pytest.mark.parametrize('arguments, margin', [
    (['--params-file', 'FAST', '-p', 'mpc.recoverable_margin:=0.3'], 0.3),
    (['-p', 'controller:=mpc', '--params-file', 'FAST', '-p', 'mpc.recoverable_margin:=0.3'],
     0.25),
])
def test_a_params_file_read_after_the_first_p_wins_over_every_p(
        arguments: list[str], margin: float) -> None:
    """rcl keeps every -p in one section, made at the first -p, and a params file's section
    when the file is read; the section made later wins. So a -p after the params file sets the
    value unless another -p came before the file (the README's "Running the nodes by hand")."""
    fast = str(CONFIG / 'mpc_fast_band.yaml')
    with loop() as harness:
        started = harness.add(NODES['auv_controller'][1], cli_args=[
            '--ros-args', *[fast if a == 'FAST' else a for a in arguments]])
        assert started.parameters.value('mpc.recoverable_margin') == margin


def test_generated_reference_is_up_to_date():
    """README tables and config/<node>.yaml are generated from the declarations; regenerate
    with `python -m auv_tools.reference_tables` after changing a parameter."""
    from auv_tools.reference_tables import ROOT, node_parameters, params_file, \
        readme_with_tables
    readme = (ROOT / 'README.md').read_text()
    assert readme_with_tables(readme) == readme
    for node in node_parameters():
        assert (ROOT / 'config' / f'{node}.yaml').read_text() == params_file(node), node
