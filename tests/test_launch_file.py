"""launch/demo.launch.py, read statically (launch/launch_ros are not installable here).

Every executable it starts is a console script, every parameter file exists and is installed,
every parameter it sets (inline or through the file's section for the node) is one the node
declares, with a value its table allows; and it is the graph ``make demo`` starts
(cdpr_ros/orchestration/demo.py). tests/test_colcon.py runs it where launch_ros imports.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml
from _install_helpers import (
    RCLPY_PARAMETERS,
    REPO,
    console_scripts,
    declared_parameters,
    shipped_data,
)

LAUNCH_FILE = REPO / 'launch' / 'demo.launch.py'
DEMO = REPO / 'cdpr_ros' / 'orchestration' / 'demo.py'
ROBOT_SIDE = REPO / 'cdpr_ros' / 'orchestration' / 'robot_side.py'  # demo.py's robot nodes
PACKAGE = 'cdpr_ros'


def _dotted(expr: ast.expr) -> str:
    """``os.path.join`` for that expression, '' for anything but names and attributes."""
    if isinstance(expr, ast.Name):
        return expr.id
    if isinstance(expr, ast.Attribute):
        prefix = _dotted(expr.value)
        return f'{prefix}.{expr.attr}' if prefix else ''
    return ''


def _call_name(node: ast.AST) -> str:
    """The called name of a call (``os.path.join``, ``Node``), '' for anything else."""
    return _dotted(node.func) if isinstance(node, ast.Call) else ''


def _kwargs(call: ast.Call) -> dict[str, ast.expr]:
    return {k.arg: k.value for k in call.keywords if k.arg is not None}


@dataclass
class LaunchedNode:
    executable: str
    name: str
    inline: dict[str, Any] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


class StaticLaunch:
    """A Python launch file's nodes with their values resolved from the argument defaults,
    following launch_ros's rules (a list holding a substitution is one string; a list of lists
    is a list of strings). ``get_package_share_directory('cdpr_ros')`` resolves to the
    checkout, whose layout the install's share mirrors (checked against setup.py)."""

    def __init__(self, path: Path) -> None:
        tree = ast.parse(path.read_text())
        self.names: dict[str, ast.expr] = {}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Assign) and len(node.targets) == 1
                    and isinstance(node.targets[0], ast.Name)):
                self.names[node.targets[0].id] = node.value
        self.arguments: dict[str, str] = {}
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
        for call in calls:
            if _call_name(call) == 'DeclareLaunchArgument':
                default = _kwargs(call).get('default_value')
                self.arguments[self.value(call.args[0])] = (
                    None if default is None else self.value(default))
        self.nodes = [self._node(c) for c in calls if _call_name(c) == 'Node']

    def is_substitution(self, expr: ast.expr) -> bool:
        if isinstance(expr, ast.Name) and expr.id in self.names:
            return self.is_substitution(self.names[expr.id])
        return _call_name(expr) == 'LaunchConfiguration'

    def value(self, expr: ast.expr) -> Any:
        if isinstance(expr, ast.Constant):
            return expr.value
        if isinstance(expr, ast.Name):
            assert expr.id in self.names, f'{expr.id} is not assigned in {LAUNCH_FILE.name}'
            return self.value(self.names[expr.id])
        if isinstance(expr, ast.List | ast.Tuple):
            values = [self.value(e) for e in expr.elts]
            if all(isinstance(e, ast.List | ast.Tuple) for e in expr.elts):
                return [v if isinstance(v, str) else ''.join(map(str, v)) for v in values]
            if any(self.is_substitution(e) for e in expr.elts):
                return ''.join(map(str, values))
            return values
        if isinstance(expr, ast.Dict):
            return {self.value(k): self.value(v) for k, v in zip(expr.keys, expr.values,
                                                                 strict=True)}
        name = _call_name(expr)
        assert isinstance(expr, ast.Call), ast.dump(expr)
        args = [self.value(a) for a in expr.args]
        if name == 'LaunchConfiguration':
            assert args[0] in self.arguments, f'LaunchConfiguration({args[0]!r}) undeclared'
            return self.arguments[args[0]]
        if name == 'ParameterValue':
            kind = _dotted(_kwargs(expr)['value_type'])
            return {'float': float, 'int': int, 'str': str,
                    'bool': yaml.safe_load}[kind](args[0])
        if name == 'get_package_share_directory':
            assert args == [PACKAGE], args
            return str(REPO)
        if name == 'os.path.join':
            return os.path.join(*args)
        raise AssertionError(f'cannot resolve {name}(...) statically')

    def _node(self, call: ast.Call) -> LaunchedNode:
        kw = _kwargs(call)
        assert self.value(kw['package']) == PACKAGE
        exe = self.value(kw['executable'])
        # a node's default name is its executable's (test_colcon lists /<exe>/list_parameters)
        node = LaunchedNode(exe, self.value(kw['name']) if 'name' in kw else exe)
        params = kw.get('parameters')
        for item in params.elts if isinstance(params, ast.List) else ():
            value = self.value(item)
            if isinstance(value, dict):
                node.inline.update(value)
            else:
                node.files.append(Path(value))
        return node


@pytest.fixture(scope='module')
def launch() -> StaticLaunch:
    return StaticLaunch(LAUNCH_FILE)


LAUNCHED = [n.name for n in StaticLaunch(LAUNCH_FILE).nodes]  # read at collection, for ids


def _file_parameters(path: Path, node_name: str) -> dict[str, Any]:
    """What a --params-file gives ``node_name``: its section and the ``/**`` wildcard."""
    data = yaml.safe_load(path.read_text()) or {}
    out: dict[str, Any] = {}
    for key in ('/**', node_name, f'/{node_name}'):
        out.update((data.get(key) or {}).get('ros__parameters') or {})
    return out


def test_launch_file_starts_console_scripts_only(launch):
    scripts = console_scripts()
    assert launch.nodes
    assert [n.executable for n in launch.nodes if n.executable not in scripts] == []
    names = [n.name for n in launch.nodes]
    assert len(set(names)) == len(names), f'two nodes share a name: {names}'


def test_launch_parameter_files_exist_and_are_installed(launch):
    installed = set(shipped_data())
    files = {f for n in launch.nodes for f in n.files}
    assert files
    for path in files:
        assert path.is_file(), path
        assert str(path.relative_to(REPO)) in installed, f'{path} not in setup.py data_files'


def test_launch_file_is_installed():
    assert str(LAUNCH_FILE.relative_to(REPO)) in shipped_data()


@pytest.mark.parametrize('name', LAUNCHED)
def test_launch_parameters_are_declared_by_their_node(launch, name):
    """Inline and file parameters of each launched node: declared, values within the table."""
    from cdpr_ros.ros.params import ParameterTable

    node = next(n for n in launch.nodes if n.name == name)
    given = {}
    for path in node.files:
        given.update(_file_parameters(path, node.name))
    given.update(node.inline)
    declared = declared_parameters(node.executable) | RCLPY_PARAMETERS
    unknown = sorted(set(given) - declared)
    assert not unknown, f'{node.executable} ({node.name}) does not declare {unknown}'
    module = console_scripts()[node.executable].split(':')[0]
    table = getattr(importlib.import_module(module), 'PARAMETERS', None)
    if isinstance(table, ParameterTable):
        for name, value in given.items():
            if name in RCLPY_PARAMETERS:
                continue
            param = table[name]
            assert param.check(value) is None, param.check(value)
            if param.low is not None and param.high is not None:
                assert param.low <= value <= param.high, (name, value)


def _demo_graph() -> dict[str, tuple[set[str], bool]]:
    """demo.py's NodeProcess calls, its robot sides' included: ``{executable: (inline
    parameter names, given a params file)}`` (``**common`` holds its params file)."""
    graph: dict[str, tuple[set[str], bool]] = {}
    calls = [*ast.walk(ast.parse(DEMO.read_text())), *ast.walk(ast.parse(ROBOT_SIDE.read_text()))]
    for call in calls:
        if _call_name(call) == 'NodeProcess':
            kw = _kwargs(call)
            params = kw.get('params')
            keys = {k.value for k in params.keys} if isinstance(params, ast.Dict) else set()
            with_file = 'params_file' in kw or any(k.arg is None for k in call.keywords)
            graph[call.args[0].value] = (keys, with_file)
    return graph


def test_launch_file_starts_the_demo_graph(launch):
    """The same executables as ``make demo``, each with (at least) the demo's inline
    parameters, demo.yaml for those it gives a params file, the defaults of the demo's run()
    (policy, rate), and the topics its bag records."""
    from cdpr_ros.orchestration.demo import recorded_topics, run

    graph = _demo_graph()
    options = {k: p.default for k, p in inspect.signature(run).parameters.items()}
    by_exe = {n.executable: n for n in launch.nodes}
    assert set(by_exe) == set(graph)
    demo_yaml = REPO / 'config' / 'demo.yaml'
    assert any(isinstance(n, ast.Constant) and n.value == demo_yaml.name
               for n in ast.walk(ast.parse(DEMO.read_text()))), 'demo.py uses another file'
    for exe, (keys, with_file) in graph.items():
        assert keys <= set(by_exe[exe].inline), (exe, keys)
        assert by_exe[exe].files == ([demo_yaml] if with_file else []), exe
    assert launch.arguments['policy'] == options['policy']
    assert float(launch.arguments['rate']) == options['rate']
    policy = by_exe['policy_controller']
    assert policy.name == options['policy'] == policy.inline['policy']
    assert policy.inline['output_topic'] == f"cdpr/{options['policy']}/cable_forces"
    assert by_exe['command_arbiter'].inline['controllers'] == ['pid', options['policy']]
    assert by_exe['bag_recorder'].inline['topics'] == recorded_topics(options['policy'])
    for exe in ('pid_controller', 'policy_controller'):
        assert by_exe[exe].inline['control_rate'] == options['rate']
