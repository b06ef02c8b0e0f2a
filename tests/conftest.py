"""Shared pytest fixtures for cdpr_ros."""

from __future__ import annotations

import os
import random
import shutil
import tempfile
from pathlib import Path

import pytest

# ---------------------------------------------------------------------------------------------
# DDS isolation (packaging, issue #2)
#
# Every test run talks DDS on its own ROS_DOMAIN_ID, only on this host (discovery and data: the
# Fast DDS profile config/fastdds_loopback.xml binds UDP to 127.0.0.1, builtin transports off;
# issue #11), and logs into a temp dir. This is applied when pytest imports this conftest, i.e.
# before any test module (and so before rclpy.init anywhere) runs; subprocesses inherit it
# through os.environ or `ros_env`.
# ---------------------------------------------------------------------------------------------

_ROS_TMP = tempfile.mkdtemp(prefix='cdpr-ros-test-')
FASTDDS_PROFILE = Path(__file__).resolve().parents[1] / 'config' / 'fastdds_loopback.xml'
if not FASTDDS_PROFILE.is_file():  # without it Fast DDS would use every interface
    raise RuntimeError(f'DDS loopback profile missing: {FASTDDS_PROFILE}')
ROS_ISOLATION_ENV = {
    # 1..100: inside the range whose ports don't collide on Linux; random per session, so two
    # runs on one machine (CI beside a developer) don't hear each other.
    'ROS_DOMAIN_ID': str(random.SystemRandom().randint(1, 100)),
    # SYSTEM_DEFAULT: the profile alone decides. LOCALHOST would make rmw_fastrtps add UDP
    # sockets on every interface beside the profile's 127.0.0.1 ones (seen with `ss -uanp`).
    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
    'FASTRTPS_DEFAULT_PROFILES_FILE': str(FASTDDS_PROFILE),  # the Fast DDS 2.x (Jazzy) name
    'FASTDDS_DEFAULT_PROFILES_FILE': str(FASTDDS_PROFILE),  # its Fast DDS 3.x name
    'ROS_STATIC_PEERS': '',
    'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
    'ROS_HOME': os.path.join(_ROS_TMP, 'ros_home'),
    'ROS_LOG_DIR': os.path.join(_ROS_TMP, 'log'),
}
os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; would warn and override
os.environ.update(ROS_ISOLATION_ENV)


@pytest.fixture(scope='session', autouse=True)
def _ros_isolation():
    """Keep the isolation env in place for the whole session; remove its temp dir after."""
    os.environ.update(ROS_ISOLATION_ENV)
    yield dict(ROS_ISOLATION_ENV)
    shutil.rmtree(_ROS_TMP, ignore_errors=True)


@pytest.fixture
def ros_env(_ros_isolation) -> dict[str, str]:
    """Environment for ROS subprocesses: os.environ plus the isolation settings (a fresh copy)."""
    env = dict(os.environ)
    env.update(_ros_isolation)
    return env


@pytest.fixture
def graph(tmp_path, ros_env):
    """A Graph of node processes (stopped at the end) that logs into the test's tmp dir and
    runs its nodes in the isolated ROS environment (``graph.env``, ``graph.log_dir``)."""
    from cdpr_ros.orchestration.graph import Graph

    with Graph() as g:
        g.log_dir = tmp_path  # type: ignore[attr-defined]
        g.env = ros_env  # type: ignore[attr-defined]
        yield g


@pytest.fixture
def client():
    """A GraphClient: an rclpy node in a private context to observe and steer the graph."""
    from cdpr_ros.orchestration.graph import GraphClient

    with GraphClient() as c:
        yield c
