"""The colcon path (issues #2, #10): both packages build with colcon, and every installed
executable runs from the install tree alone, with the checkout out of reach.

Uses colcon from PyPI (requirements/test.txt) with the venv's ros-jazzy-* wheels as the only
underlay, in a temp workspace, exactly as README's workspace commands do on a real Jazzy install.
"""

from __future__ import annotations

import filecmp
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from _install_helpers import (
    console_scripts,
    declared_parameters,
    import_errors,
    no_checkout_env,
    shipped_data,
    sourced,
)

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
PY_SITE = f'lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages'
CONSOLE_SCRIPTS = [
    'sim_node', 'pid_controller', 'model_based_controller', 'box_model_based_controller',
    'policy_controller',
    'trajectory_publisher',
    'command_arbiter', 'bag_recorder', 'bag_player', 'state_estimator', 'servo_driver',
    'foxglove_bridge', 'cdpr-eval', 'cdpr-train', 'cdpr-bag', 'compose',
]


@pytest.fixture(scope='module')
def colcon_ws(tmp_path_factory):
    """Run `colcon build` of cdpr_msgs + cdpr_ros once; return (workspace, env)."""
    colcon = VENV / 'bin' / 'colcon'
    assert colcon.is_file(), 'colcon missing from the venv: install requirements/test.txt'
    ws = tmp_path_factory.mktemp('colcon_ws')
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('AMENT_', 'COLCON_')) and k not in ('PYTHONPATH',)}
    env.update({
        'AMENT_PREFIX_PATH': str(VENV),
        'CMAKE_PREFIX_PATH': str(VENV),
        'PATH': f'{VENV / "bin"}{os.pathsep}{env.get("PATH", "")}',
        'COLCON_HOME': str(ws / 'colcon_home'),  # no user defaults/mixins
        # one compiler at a time: `make test` runs this beside the real-time graph tests
        # (tests/conftest.py), where it may take one core as CI's CPU hog does, not two
        # (MAKEFLAGS: colcon passes the build tool no -j of its own; cmake --build takes
        # CMAKE_BUILD_PARALLEL_LEVEL, for make and ninja alike)
        'MAKEFLAGS': '-j1', 'CMAKE_BUILD_PARALLEL_LEVEL': '1',
    })
    if shutil.which('ninja'):
        env['CMAKE_GENERATOR'] = 'Ninja'
    cmd = [
        str(colcon), '--log-base', str(ws / 'log'),
        'build', '--parallel-workers', '1',
        '--base-paths', str(REPO), str(REPO / 'msg_defs'),
        '--build-base', str(ws / 'build'),
        '--install-base', str(ws / 'install'),
        '--event-handlers', 'console_direct-', 'console_stderr-',
        '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF',
        '-DCMAKE_BUILD_TYPE=Release', '-Wno-dev',
    ]
    t0 = time.monotonic()
    out = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    elapsed = time.monotonic() - t0
    if out.returncode != 0:
        logs = '\n'.join(
            f'--- {p}\n{p.read_text(errors="replace")[-4000:]}'
            for p in sorted((ws / 'log').glob('latest_build/*/stderr.log')))
        pytest.fail(f'colcon build failed ({elapsed:.0f}s):\n{out.stdout}\n{out.stderr}\n{logs}')
    print(f'colcon build: {elapsed:.1f}s')
    return ws, env


def test_colcon_builds_both_packages(colcon_ws):
    ws, _ = colcon_ws
    install = ws / 'install'
    assert (install / 'cdpr_msgs' / PY_SITE / 'cdpr_msgs' / 'msg' / '__init__.py').is_file()
    assert (install / 'cdpr_msgs' / 'share' / 'cdpr_msgs' / 'msg' / 'CableForces.msg').is_file()
    index = install / 'cdpr_ros' / 'share' / 'ament_index' / 'resource_index' / 'packages'
    assert (index / 'cdpr_ros').is_file()
    assert (install / 'cdpr_ros' / 'share' / 'cdpr_ros' / 'package.xml').is_file()
    for script in CONSOLE_SCRIPTS:
        exe = install / 'cdpr_ros' / 'lib' / 'cdpr_ros' / script
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        shebang = exe.read_text().splitlines()[0]
        # colcon ran setup.py with the venv python, so the nodes run with the venv's wheels.
        interp = Path(shebang.removeprefix('#!'))
        assert shebang.startswith('#!') and interp.parent == VENV / 'bin', shebang
    # The colcon-built cdpr_msgs (not the venv's copy) wins once the workspace is sourced.
    probe = subprocess.run(
        ['bash', '-c', 'source install/local_setup.bash && '
         'python -c "import cdpr_msgs.msg as m; print(m.__file__)"'],
        cwd=ws, env=colcon_ws[1], capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr
    assert Path(probe.stdout.strip()).is_relative_to(install / 'cdpr_msgs'), probe.stdout


def test_colcon_install_has_the_data(colcon_ws):
    """config/, policies/, launch/, package.xml and LICENSE land in share/cdpr_ros, unchanged."""
    ws, _ = colcon_ws
    share = ws / 'install' / 'cdpr_ros' / 'share' / 'cdpr_ros'
    missing = [f for f in shipped_data() if not (share / f).is_file()]
    assert not missing, f'not installed to {share}: {missing}'
    changed = [f for f in shipped_data() if not filecmp.cmp(REPO / f, share / f, shallow=False)]
    assert not changed, changed


def test_every_console_script_is_tested():
    assert set(console_scripts()) == set(CONSOLE_SCRIPTS) == set(NODE_ARGS) | set(CLIS) | {
        'compose'}


# ---------------------------------------------------------------------------------------------
# The installed executables with the checkout out of reach (issue #10): the venv's editable
# finder maps cdpr_ros/sim_node back to the checkout, so a package missing from install/ (no
# __init__.py: find_packages skips it) would still import. tests/_no_checkout/sitecustomize.py
# drops that finder and logs where every cdpr_ros/sim_node module came from.
# ---------------------------------------------------------------------------------------------

NODE_ARGS = {  # executable -> extra --ros-args; the rest is each node's defaults
    'sim_node': ['-p', 'state_rate:=50.0'],
    'pid_controller': [],  # tuned gains from share/cdpr_ros/config
    'model_based_controller': [],  # its tuned gains from there too
    'box_model_based_controller': [],  # waits for cdpr/odometry
    'policy_controller': [],  # the default policy from share/cdpr_ros/policies
    'trajectory_publisher': [],
    'command_arbiter': [],
    'bag_recorder': ['-p', 'topics:=[/cdpr/state]', '-p', 'output:={tmp}/recorded'],
    'bag_player': ['-p', 'bag:={tmp}/circle_pid', '-p', 'start_paused:=true'],
    'state_estimator': [],
    'servo_driver': [],  # unconfigured until ~/change_state: only its services come up
    'foxglove_bridge': ['-p', 'port:=0'],  # any free port: the test machine may hold 8765
}
CLIS = ['cdpr-eval', 'cdpr-train', 'cdpr-bag']
COME_UP_S = 120.0  # all of them at once on a loaded 2-core machine; typically 10-20 s
# A request sent before the server has matched this client's reply reader is answered into the
# void ("failed to send response (timeout)" in the node's log; seen in a full run for
# command_arbiter, which then never answered): the request is sent again after this long.
RESEND_S = 5.0


@dataclass
class NodeRun:
    proc: subprocess.Popen
    output: Path
    imports: Path
    parameters: list[str] | None = None
    returncode: int | None = None
    requests: int = 0  # list_parameters requests sent
    service_seen: bool = False  # its list_parameters service was there at some point


def _stop(proc: subprocess.Popen, timeout: float = 15.0) -> int | None:
    """SIGINT, as Ctrl-C would; the exit code, or None if it had to be killed."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None
    return proc.returncode


def _run_env(colcon_ws, isolation: dict[str, str]) -> dict[str, str]:
    """The ROS test isolation plus the build's underlay, nothing sourced yet."""
    _, build_env = colcon_ws
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    env.update(isolation)
    env.update({k: build_env[k] for k in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'PATH')})
    return env


@pytest.fixture(scope='module')
def installed_nodes(colcon_ws, _ros_isolation, tmp_path_factory):
    """Start the installed nodes at once, list each one's parameters through a real
    rclpy client, take one /cdpr/state message, stop them with SIGINT; return the runs."""
    import rclpy
    from cdpr_msgs.msg import EndEffectorState
    from rcl_interfaces.srv import ListParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    ws, _ = colcon_ws
    tmp = tmp_path_factory.mktemp('installed_nodes')
    shutil.copytree(REPO / 'bags' / 'circle_pid', tmp / 'circle_pid')
    env = no_checkout_env(_run_env(colcon_ws, _ros_isolation))
    lib = ws / 'install' / 'cdpr_ros' / 'lib' / 'cdpr_ros'
    runs: dict[str, NodeRun] = {}
    for exe, extra in NODE_ARGS.items():
        args = ' '.join(shlex.quote(a.format(tmp=tmp)) for a in extra)
        output, imports = tmp / f'{exe}.log', tmp / f'imports-{exe}'
        with output.open('wb') as out:
            proc = subprocess.Popen(sourced(f'{lib / exe} --ros-args {args}', imports), cwd=ws,
                                    env=env, stdout=out, stderr=subprocess.STDOUT)
        runs[exe] = NodeRun(proc, output, imports)

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    states: list[EndEffectorState] = []
    try:
        node = rclpy.create_node('colcon_test_client', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        node.create_subscription(EndEffectorState, '/cdpr/state', states.append,
                                 qos_profile_sensor_data)  # matches reliable and best effort
        clients = {exe: node.create_client(ListParameters, f'/{exe}/list_parameters')
                   for exe in runs}
        futures: dict[str, list] = {exe: [] for exe in runs}
        sent_at: dict[str, float] = {}
        deadline = time.monotonic() + COME_UP_S
        while time.monotonic() < deadline:
            now = time.monotonic()
            for exe, client in clients.items():
                run = runs[exe]
                if run.parameters is None and client.service_is_ready():
                    run.service_seen = True
                    if now - sent_at.get(exe, -RESEND_S) >= RESEND_S:
                        futures[exe].append(client.call_async(ListParameters.Request()))
                        sent_at[exe], run.requests = now, run.requests + 1
                for future in futures[exe]:
                    if future.done() and run.parameters is None:
                        run.parameters = list(future.result().result.names)
            pending = [r for r in runs.values() if r.parameters is None and r.proc.poll() is None]
            if not pending and states:
                break
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        for run in runs.values():
            run.returncode = _stop(run.proc)
    return runs, states


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('exe', sorted(NODE_ARGS))
def test_installed_node_runs_from_install_alone(installed_nodes, colcon_ws, exe):
    """Comes up (its parameter list over a real client), every declared parameter listed,
    exits 0 on SIGINT, and every cdpr_ros/sim_node module it imported is from install/."""
    runs, states = installed_nodes
    run = runs[exe]
    output = run.output.read_text(errors='replace')[-4000:]
    assert run.parameters is not None, (
        f'{exe} never answered list_parameters: {run.requests} request(s) sent '
        f'{RESEND_S:g} s apart, its service {"seen" if run.service_seen else "never seen"} '
        f'(exit code {run.returncode}; None: still running after {COME_UP_S} s):\n{output}')
    missing = declared_parameters(exe) - set(run.parameters)
    assert not missing, f'{exe} lists {sorted(run.parameters)}; missing {sorted(missing)}'
    assert run.returncode == 0, f'{exe} exit code {run.returncode} on SIGINT:\n{output}'
    module = console_scripts()[exe].split(':')[0]
    install = colcon_ws[0] / 'install' / 'cdpr_ros'
    assert import_errors(run.imports, install, module) == [], output
    if exe == 'sim_node':
        assert states, f'no EndEffectorState on /cdpr/state from the installed sim_node:\n{output}'


@pytest.mark.parametrize('exe', CLIS)
def test_installed_cli_help_from_install_alone(colcon_ws, _ros_isolation, tmp_path, exe):
    ws, _ = colcon_ws
    env = no_checkout_env(_run_env(colcon_ws, _ros_isolation))
    exe_path = ws / 'install' / 'cdpr_ros' / 'lib' / 'cdpr_ros' / exe
    imports = tmp_path / 'imports'
    out = subprocess.run(sourced(f'{exe_path} --help', imports), cwd=ws, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-4000:]
    assert out.stdout.startswith(f'usage: {exe}'), out.stdout[:400]
    module = console_scripts()[exe].split(':')[0]
    assert import_errors(imports, ws / 'install' / 'cdpr_ros', module) == []


PRINT_PATHS = ('from cdpr_ros import paths; print(paths.__file__); print(paths.config_dir()); '
               'print(paths.policies_dir())')


@pytest.mark.parametrize('sourced_ws', [True, False], ids=['sourced', 'no-AMENT_PREFIX_PATH'])
def test_installed_data_dirs_are_the_install_share(colcon_ws, tmp_path, sourced_ws):
    """config_dir()/policies_dir() of the installed package: its own share/cdpr_ros, also with
    no AMENT_PREFIX_PATH (only PYTHONPATH naming the install), never the checkout."""
    ws, build_env = colcon_ws
    install = ws / 'install' / 'cdpr_ros'
    env = no_checkout_env({k: v for k, v in build_env.items() if not k.startswith('AMENT_')})
    if sourced_ws:
        env['AMENT_PREFIX_PATH'] = build_env['AMENT_PREFIX_PATH']
        cmd = sourced(f'{sys.executable} -c {shlex.quote(PRINT_PATHS)}')
    else:
        env['PYTHONPATH'] += os.pathsep + str(install / PY_SITE)
        cmd = [sys.executable, '-c', PRINT_PATHS]
    out = subprocess.run(cmd, cwd=tmp_path if not sourced_ws else ws, env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-4000:]
    module, config, policies = (Path(line) for line in out.stdout.split())
    assert module.is_relative_to(install), module
    share = install / 'share' / 'cdpr_ros'
    assert (config, policies) == (share / 'config', share / 'policies')


def _launch_ros_missing() -> str:
    """Why launch_ros cannot run here ('' where it can)."""
    try:  # not find_spec('launch'): the checkout's launch/ folder is a namespace package
        import launch.actions  # noqa: F401
        import launch_ros.actions  # noqa: F401
    except ImportError as exc:
        return (f'launch_ros is not importable here ({exc}; it is not on PyPI): the launch '
                'file is checked statically by tests/test_launch_file.py')
    return ''


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(bool(_launch_ros_missing()), reason=_launch_ros_missing() or 'importable')
def test_demo_launch_file_runs_with_launch_ros(colcon_ws, _ros_isolation, tmp_path):
    """``launch/demo.launch.py`` from the install, run by launch_ros: the loop closes (state and
    arbitrated commands flow), and Ctrl-C stops it. Where launch_ros is missing (it is not on
    PyPI), tests/test_launch_file.py checks the file statically."""
    import rclpy
    from cdpr_msgs.msg import CableForces, EndEffectorState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    ws, _ = colcon_ws
    launch_file = ws / 'install' / 'cdpr_ros' / 'share' / 'cdpr_ros' / 'launch' / 'demo.launch.py'
    bag = tmp_path / 'bag'
    run_launch = ('import sys, launch; '
                  'from launch.actions import IncludeLaunchDescription; '
                  'from launch.launch_description_sources import PythonLaunchDescriptionSource; '
                  'ls = launch.LaunchService(); '
                  'ls.include_launch_description(IncludeLaunchDescription('
                  f'PythonLaunchDescriptionSource({str(launch_file)!r}), '
                  f'launch_arguments={{"bag": {str(bag)!r}}}.items())); '
                  'sys.exit(ls.run())')
    env = no_checkout_env(_run_env(colcon_ws, _ros_isolation))
    output = tmp_path / 'launch.log'
    with output.open('wb') as out:
        proc = subprocess.Popen(sourced(f'{sys.executable} -c {shlex.quote(run_launch)}'),
                                cwd=tmp_path, env=env, stdout=out, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    got: dict[str, int] = {'state': 0, 'forces': 0}
    try:
        node = rclpy.create_node('launch_test_listener', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        for key, typ, topic in (('state', EndEffectorState, '/cdpr/state'),
                                ('forces', CableForces, '/cdpr/cable_forces')):
            node.create_subscription(typ, topic, lambda _, k=key: got.__setitem__(k, got[k] + 1),
                                     qos_profile_sensor_data)
        deadline = time.monotonic() + COME_UP_S
        while min(got.values()) < 5 and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        returncode = _stop(proc, timeout=30.0)
    log = output.read_text(errors='replace')[-4000:]
    assert min(got.values()) >= 5, f'messages {got} within {COME_UP_S} s:\n{log}'
    assert returncode is not None, f'launch did not stop on SIGINT:\n{log}'
    assert (bag / 'metadata.yaml').is_file(), f'the bag_recorder closed no bag in {bag}:\n{log}'


def test_installed_compose_from_install_alone(colcon_ws, _ros_isolation, tmp_path):
    """The composed-mode container is installed: named nodes it does not know are a one-line
    error (exit 2), and it imports from install/ alone."""
    ws, _ = colcon_ws
    env = no_checkout_env(_run_env(colcon_ws, _ros_isolation))
    exe_path = ws / 'install' / 'cdpr_ros' / 'lib' / 'cdpr_ros' / 'compose'
    imports = tmp_path / 'imports'
    out = subprocess.run(sourced(f'{exe_path} sim_node bogus_node', imports), cwd=ws, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr[-4000:]
    assert "cannot compose 'bogus_node'" in out.stderr, out.stderr[-2000:]
    module = console_scripts()['compose'].split(':')[0]
    assert import_errors(imports, ws / 'install' / 'cdpr_ros', module) == []
