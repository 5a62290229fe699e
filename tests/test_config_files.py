"""The params files in config/ name exactly the parameters the nodes declare, with values of
the declared kinds (so `--params-file config/<node>.yaml` always starts the node)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from auv_controller_node.laws import LAWS
from auv_controller_node.node import CONTROLLER_NODE_PARAMETERS
from auv_observer_node.node import OBSERVER_NODE_PARAMETERS
from auv_observer_node.observers import OBSERVERS
from auv_sim_node.node import SIM_PARAMETERS
from auv_tools.ros_params import coerce

CONFIG = Path(__file__).resolve().parent.parent / 'config'


def flatten(tree: dict, prefix: str = '') -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f'{prefix}{key}.'))
        else:
            out[prefix + key] = value
    return out


def declared(specs, registry) -> dict:
    names = {s.name: s for s in specs}
    for entry, cls in registry.items():
        names.update({f'{entry}.{s.name}': s for s in cls.parameters})
    return names


@pytest.mark.parametrize('file, node, specs', [
    ('auv_sim.yaml', 'auv_sim', declared(SIM_PARAMETERS, {})),
    ('auv_observer.yaml', 'auv_observer', declared(OBSERVER_NODE_PARAMETERS, OBSERVERS)),
    ('auv_controller.yaml', 'auv_controller', declared(CONTROLLER_NODE_PARAMETERS, LAWS)),
])
def test_params_file_matches_the_declared_parameters(file, node, specs):
    document = yaml.safe_load((CONFIG / file).read_text())
    values = flatten(document[node]['ros__parameters'])
    assert set(values) == set(specs)
    for name, value in values.items():
        assert coerce(specs[name], value) == specs[name].default, name


def test_lockstep_file_only_sets_known_parameters():
    document = yaml.safe_load((CONFIG / 'lockstep.yaml').read_text())
    assert set(document) == {'auv_sim', 'auv_observer', 'auv_controller'}
    assert document['auv_sim']['ros__parameters'] == {'lockstep': True}
    for node in ('auv_observer', 'auv_controller'):
        assert document[node]['ros__parameters'] == {'use_sim_time': True}


def test_generated_reference_is_up_to_date():
    """README tables and config/<node>.yaml are generated from the ParamSpecs; regenerate
    with `python -m auv_tools.reference_tables` after changing a parameter."""
    from auv_tools.reference_tables import ROOT, node_parameters, params_file, \
        readme_with_tables
    readme = (ROOT / 'README.md').read_text()
    assert readme_with_tables(readme) == readme
    for node in node_parameters():
        assert (ROOT / 'config' / f'{node}.yaml').read_text() == params_file(node), node
