"""The colcon path (issue #2): both packages build with colcon, and an installed node comes up.

Uses colcon from PyPI (requirements/test.txt) with the venv's ros-jazzy-* wheels as the only
underlay, in a temp workspace, exactly as README's workspace commands do on a real Jazzy install.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
PY_SITE = f'lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages'
CONSOLE_SCRIPTS = [
    'sim_node', 'pid_controller', 'policy_controller', 'trajectory_publisher',
    'command_arbiter', 'bag_recorder', 'bag_player', 'cdpr-eval', 'cdpr-train', 'cdpr-bag',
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
    })
    if shutil.which('ninja'):
        env['CMAKE_GENERATOR'] = 'Ninja'
    cmd = [
        str(colcon), '--log-base', str(ws / 'log'),
        'build',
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


@pytest.mark.ros
def test_colcon_installed_sim_node_publishes_state(colcon_ws, ros_env):
    ws, build_env = colcon_ws
    env = dict(ros_env)
    env.update({k: build_env[k] for k in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'PATH')})
    env.pop('PYTHONPATH', None)
    exe = ws / 'install' / 'cdpr_ros' / 'lib' / 'cdpr_ros' / 'sim_node'
    node = subprocess.Popen(
        ['bash', '-c', f'source install/local_setup.bash && exec {exe} '
         '--ros-args -p state_rate:=50.0'],
        cwd=ws, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    import rclpy
    from cdpr_msgs.msg import EndEffectorState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    got: list[EndEffectorState] = []
    try:
        sub_node = rclpy.create_node('colcon_test_listener', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(sub_node)
        # Sensor-data QoS (best effort) matches both a reliable and a best-effort publisher.
        sub_node.create_subscription(EndEffectorState, '/cdpr/state', got.append,
                                     qos_profile_sensor_data)
        deadline = time.monotonic() + 30.0
        while not got and time.monotonic() < deadline and node.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        sub_node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        if node.poll() is None:
            node.send_signal(2)
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
    if not got:
        out = node.stdout.read() if node.stdout else ''
        pytest.fail(f'no EndEffectorState on /cdpr/state within 30 s; sim_node rc='
                    f'{node.returncode}, output:\n{out[-4000:]}')
