"""Shared by the install tests: what setup.py installs, runs with the checkout out of reach,
and the parameters each node declares."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import os
import shlex
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NO_CHECKOUT_SITE = Path(__file__).with_name('_no_checkout')  # its sitecustomize hides REPO
# Every node declares these itself (rclpy), whatever its table says.
RCLPY_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


def console_scripts(repo: Path = REPO) -> dict[str, str]:
    """setup.py's console_scripts: ``{name: 'module:function'}`` (read, not run)."""
    tree = ast.parse((repo / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    specs = ast.literal_eval(value)
                    return dict(tuple(part.strip() for part in s.split('=', 1)) for s in specs)
    raise AssertionError('no console_scripts in setup.py')


def shipped_data(repo: Path = REPO) -> list[str]:
    """Files the install must put under share/cdpr_ros, relative to it (checkout layout)."""
    out = ['package.xml', 'LICENSE']
    for folder, patterns in (('config', ('*.yaml',)),
                             ('policies', ('*.zip', '*.json', '*.npz', '*.onnx')),
                             ('launch', ('*.launch.py',))):
        for pattern in patterns:
            out += [str(p.relative_to(repo)) for p in (repo / folder).rglob(pattern)]
    return sorted(out)


def no_checkout_env(env: dict[str, str], import_log: Path | None = None) -> dict[str, str]:
    """``env`` plus the sitecustomize that hides the checkout (and, given ``import_log``,
    logs the imported modules). PYTHONPATH holds only that folder: sourcing a colcon workspace
    prepends to it."""
    env = {k: v for k, v in env.items() if k != 'CDPR_IMPORT_LOG'}
    env['PYTHONPATH'] = str(NO_CHECKOUT_SITE)
    env['CDPR_CHECKOUT'] = str(REPO)
    if import_log is not None:
        env['CDPR_IMPORT_LOG'] = str(import_log)
    return env


def sourced(command: str, import_log: Path | None = None) -> list[str]:
    """``bash -c`` that sources the workspace in the cwd, then execs ``command`` (logging its
    imports to ``import_log``, not those of the setup script's own Python)."""
    log = '' if import_log is None else f'export CDPR_IMPORT_LOG={shlex.quote(str(import_log))} && '
    return ['bash', '-c', f'source install/local_setup.bash && {log}exec {command}']


def import_logs(import_log: Path) -> list[dict]:
    """What each process run with :func:`no_checkout_env` imported (``argv``, ``modules``)."""
    logs = sorted(import_log.parent.glob(f'{import_log.name}.*.json'))
    return [json.loads(p.read_text()) for p in logs]


def import_errors(import_log: Path, root: Path, entry_module: str) -> list[str]:
    """Reasons the processes behind ``import_log`` did not run ``entry_module`` from ``root``:
    no log, the module not imported, or a ``cdpr_ros``/``sim_node`` module from elsewhere."""
    logs = import_logs(import_log)
    if not logs:
        return [f'no import log {import_log}.*.json (did the process exit normally?)']
    errors = []
    modules = {name: file for log in logs for name, file in log['modules'].items()}
    if entry_module not in modules:
        errors.append(f'{entry_module} was not imported')
    for name, file in sorted(modules.items()):
        if file is None or not Path(file).resolve().is_relative_to(root.resolve()):
            errors.append(f'{name} from {file}, not from {root}')
    return errors


def _ast_declared(module: str, seen: set[str]) -> set[str]:
    """``declare_parameter('name', ...)`` names in a module and the node modules it imports."""
    if module in seen:
        return set()
    seen.add(module)
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin, module
    tree = ast.parse(Path(spec.origin).read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == 'declare_parameter' and node.args
                and isinstance(node.args[0], ast.Constant)):
            names.add(node.args[0].value)
        elif (isinstance(node, ast.ImportFrom) and node.module
              and node.module.startswith('cdpr_ros.nodes.')):
            names |= _ast_declared(node.module, seen)
    return names


def declared_parameters(executable: str) -> set[str]:
    """The parameters the node behind ``executable`` declares: its module's ``PARAMETERS``
    table where it has one, else the names its ``declare_parameter`` calls give."""
    from cdpr_ros.ros.params import ParameterTable

    module = console_scripts()[executable].split(':')[0]
    table = getattr(importlib.import_module(module), 'PARAMETERS', None)
    if isinstance(table, ParameterTable):
        return {p.name for p in table}
    return _ast_declared(module, set())


def venv_site_packages(prefix: Path) -> Path:
    """``<prefix>/lib/pythonX.Y/site-packages`` of a venv made by this Python."""
    import sysconfig

    rel = Path(sysconfig.get_path('purelib', vars={'base': '.', 'platbase': '.'}))
    return prefix / os.path.normpath(rel)
