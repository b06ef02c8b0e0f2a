"""One parameter scheme: every YAML in config/ and the docs' parameter tables agree with the
nodes' ParameterTables (so code, YAML and docs cannot disagree)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
_spec = importlib.util.spec_from_file_location("param_docs", REPO / "tools" / "param_docs.py")
assert _spec is not None and _spec.loader is not None
param_docs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(param_docs)

# config/*.yaml files that are not node parameter files: gains tables, the servo bus, robot
# descriptions (robot_*.yaml) and MuJoCo model mappings (mujoco_*.yaml).
NOT_PARAMS = {"pid_gains.yaml", "model_based_gains.yaml", "pid_gains_paper.yaml",
              "model_based_gains_paper.yaml", "servo_bus.yaml"}
PARAM_FILES = sorted(p.name for p in CONFIG.glob("*.yaml")
                     if p.name not in NOT_PARAMS and not p.name.startswith(("robot_", "mujoco_")))


def test_every_node_has_a_table_and_a_params_file():
    for node in param_docs.NODE_MODULES:
        assert len(param_docs.parameter_table(node).params) > 0
        assert f"{node}.yaml" in PARAM_FILES, f"config/{node}.yaml is missing"


@pytest.mark.parametrize("name", PARAM_FILES)
def test_params_file_lists_only_what_differs_from_the_defaults(name):
    data = yaml.safe_load((CONFIG / name).read_text())
    assert isinstance(data, dict) and data, f"{name}: not a params file"
    for node, section in data.items():
        assert node in param_docs.NODE_MODULES, f"{name}: unknown node {node}"
        assert list(section) == ["ros__parameters"], f"{name}: {node} needs ros__parameters"
        table = param_docs.parameter_table(node)
        for key, value in (section["ros__parameters"] or {}).items():
            assert key in table.params, f"{name}: {key} is not a parameter of {node}"
            assert value != table[key].default, f"{name}: {node}.{key} repeats its default"
            assert table[key].check(value) is None, f"{name}: {node}.{key}: {value!r}"


def test_readme_parameter_tables_are_generated_from_the_node_tables():
    documented = []
    for page in param_docs.pages():
        text = page.read_text()
        documented += param_docs.documented_nodes(text)
        assert param_docs.render(text) == text, f"{page} is stale: run tools/param_docs.py"
    assert sorted(documented) == sorted(param_docs.NODE_MODULES)
