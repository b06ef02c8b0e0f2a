"""Packaging checks (issue #2): cdpr_msgs built into the venv, and usable over Fast DDS."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HELPER = Path(__file__).with_name('_pubsub_helper.py')

EXPECTED_FIELDS = {
    'EndEffectorState': {
        'header': 'std_msgs/Header',
        'position': 'geometry_msgs/Point',
        'velocity': 'geometry_msgs/Vector3',
        'cable_lengths': 'sequence<double>',
        'tensions': 'sequence<double>',
    },
    'CableForces': {
        'header': 'std_msgs/Header',
        'tensions': 'sequence<double>',
        'controller': 'string',
    },
    'TrajectorySetpoint': {
        'header': 'std_msgs/Header',
        'position': 'geometry_msgs/Point',
        'velocity': 'geometry_msgs/Vector3',
        'acceleration': 'geometry_msgs/Vector3',
        'trajectory': 'string',
        'index': 'uint32',
        'segment': 'uint32',
        'final': 'boolean',
    },
}


@pytest.mark.parametrize('name', sorted(EXPECTED_FIELDS))
def test_cdpr_msgs_fields(name):
    import cdpr_msgs.msg

    cls = getattr(cdpr_msgs.msg, name)
    assert cls.get_fields_and_field_types() == EXPECTED_FIELDS[name]
    from rclpy.type_support import check_for_type_support

    # The generated C extension and type support libraries must load, not just the Python class.
    check_for_type_support(cls)
    assert cls().header.frame_id == ''


def test_cdpr_msgs_imports_with_nothing_sourced(tmp_path):
    """The venv python alone finds rclpy and cdpr_msgs: no ROS env, cwd outside the repo."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('AMENT_', 'COLCON_', 'ROS_', '_ROS_WHEELS'))
           and k not in ('CMAKE_PREFIX_PATH', 'LD_LIBRARY_PATH', 'PYTHONPATH')}
    code = ('import rclpy, cdpr_msgs.msg as m; '
            'from rclpy.type_support import check_for_type_support as c; '
            '[c(t) for t in (m.EndEffectorState, m.CableForces, m.TrajectorySetpoint)]; '
            'print(m.__file__)')
    out = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()).is_relative_to(sys.prefix)


def _values() -> dict:
    r = random.Random()
    vec = lambda: [round(r.uniform(-2, 2), 6) for _ in range(3)]  # noqa: E731
    return {
        'duration': 30.0,
        'state': {
            'stamp': [r.randint(1, 10**6), r.randint(0, 10**9 - 1)],
            'frame_id': 'world',
            'position': vec(),
            'velocity': vec(),
            'cable_lengths': [r.uniform(0.1, 3.0) for _ in range(4)],
            'tensions': [r.uniform(0.0, 100.0) for _ in range(4)],
        },
        'forces': {
            'stamp': [r.randint(1, 10**6), r.randint(0, 10**9 - 1)],
            'tensions': [r.uniform(0.0, 100.0) for _ in range(4)],
            'controller': 'pid',
        },
        'setpoint': {
            'position': vec(),
            'velocity': vec(),
            'acceleration': vec(),
            'trajectory': 'circle',
            'index': r.randint(0, 2**32 - 1),
            'segment': r.randint(0, 1000),
            'final': True,
        },
    }


def _xyz(v):
    return [v.x, v.y, v.z]


@pytest.mark.ros
def test_cdpr_msgs_cross_process_fastdds(ros_env):
    """A publisher subprocess sends cdpr_msgs messages; this process receives them intact."""
    import rclpy
    from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile

    assert os.environ['ROS_DOMAIN_ID'] == ros_env['ROS_DOMAIN_ID']
    values = _values()
    pub = subprocess.Popen([sys.executable, str(HELPER), json.dumps(values)], env=ros_env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('cdpr_msgs_test_subscriber', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        got: dict[str, object] = {}
        qos = QoSProfile(depth=10)
        for topic, typ in (('state', EndEffectorState), ('forces', CableForces),
                           ('setpoint', TrajectorySetpoint)):
            node.create_subscription(typ, f'/test/{topic}',
                                     lambda m, t=topic: got.setdefault(t, m), qos)
        deadline = time.monotonic() + 30.0
        while len(got) < 3 and time.monotonic() < deadline and pub.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        if len(got) < 3:
            pub.kill()
            out, err = pub.communicate(timeout=10)
            pytest.fail(f'received only {sorted(got)}; publisher rc={pub.returncode}\n'
                        f'stdout:\n{out}\nstderr:\n{err}')
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        if pub.poll() is None:
            pub.send_signal(2)
            try:
                pub.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pub.kill()
                pub.wait()

    s, st = values['state'], got['state']
    assert [st.header.stamp.sec, st.header.stamp.nanosec] == s['stamp']
    assert st.header.frame_id == s['frame_id']
    assert _xyz(st.position) == s['position']
    assert _xyz(st.velocity) == s['velocity']
    assert list(st.cable_lengths) == s['cable_lengths']  # float64: bit-exact round trip
    assert list(st.tensions) == s['tensions']

    f, fo = values['forces'], got['forces']
    assert [fo.header.stamp.sec, fo.header.stamp.nanosec] == f['stamp']
    assert list(fo.tensions) == f['tensions']
    assert fo.controller == f['controller']

    p, sp = values['setpoint'], got['setpoint']
    assert _xyz(sp.position) == p['position']
    assert _xyz(sp.velocity) == p['velocity']
    assert _xyz(sp.acceleration) == p['acceleration']
    assert (sp.trajectory, sp.index, sp.segment, sp.final) == (
        p['trajectory'], p['index'], p['segment'], p['final'])
