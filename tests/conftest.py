"""Shared pytest fixtures for cdpr_ros."""

from __future__ import annotations

import os
import random
import shutil
import tempfile
from collections.abc import Mapping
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


def _domain_id(environ: Mapping[str, str]) -> int:
    """A random ROS domain in 1..100 for this session; under pytest-xdist (``make test`` runs
    two workers) consecutive domains from one random base drawn from the run's shared id, so
    two workers of one run never share a domain."""
    run_id = environ.get('PYTEST_XDIST_TESTRUNUID')
    if not run_id:
        return random.SystemRandom().randint(1, 100)
    workers = int(environ['PYTEST_XDIST_WORKER_COUNT'])
    index = int(environ['PYTEST_XDIST_WORKER'].removeprefix('gw'))
    return 1 + int(run_id, 16) % (101 - workers) + index


_ROS_TMP = tempfile.mkdtemp(prefix='cdpr-ros-test-')
FASTDDS_PROFILE = Path(__file__).resolve().parents[1] / 'config' / 'fastdds_loopback.xml'
if not FASTDDS_PROFILE.is_file():  # without it Fast DDS would use every interface
    raise RuntimeError(f'DDS loopback profile missing: {FASTDDS_PROFILE}')
ROS_ISOLATION_ENV = {
    # 1..100: inside the range whose ports don't collide on Linux; random per session, so two
    # runs on one machine (CI beside a developer) don't hear each other, and one per xdist worker
    # of a session (_domain_id).
    'ROS_DOMAIN_ID': str(_domain_id(os.environ)),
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


DDS_FIXTURES = {'graph', 'client', 'ros_env'}
BESIDE_THE_GRAPH_TESTS = {
    # DDS tests that assert no rate, latency or timeout shorter than their set-up: they may run
    # beside the real-time graph tests, as CI's CPU hog does (test_colcon builds on one core)
    'test_colcon.py', 'test_bag_reading.py', 'test_config_errors.py', 'test_compose.py',
    'test_policy_files.py', 'test_foxglove_bridge.py', 'test_packaging.py', 'test_install.py',
    'test_launch_file.py', 'test_runner_errors.py', 'test_controller_params.py',
    'test_parameters.py', 'test_network.py'}


def _runs_nodes(item: pytest.Item) -> bool:
    return bool(item.get_closest_marker('ros') or DDS_FIXTURES & set(item.fixturenames))


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test``: ``-n 2 --dist loadgroup``) each test module runs on one
    worker (its module fixtures once), and every module that runs nodes over DDS is in one group,
    "dds": one worker runs them one at a time, as a plain run does, while the other worker runs
    the ROS-free modules and BESIDE_THE_GRAPH_TESTS (a CPU load the graph tests' real-time
    bounds already meet under CI's CPU hog)."""
    graph_modules = {item.path.name for item in items if _runs_nodes(item)}
    for item in items:
        name = item.path.name
        group = 'dds' if name in graph_modules - BESIDE_THE_GRAPH_TESTS else name
        item.add_marker(pytest.mark.xdist_group(group))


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


# ---------------------------------------------------------------------------------------------
# Reliability figures (issue #23): with CDPR_FIGURES_OUT=results/reliability.json, the figures
# the tests record (tests/_figures.py) and their outcomes go there; else nothing happens.
# ---------------------------------------------------------------------------------------------
def pytest_runtest_logreport(report):
    import _figures

    _figures.outcome(report.nodeid, report.when, report.outcome)


def pytest_sessionfinish(session):
    import _figures

    _figures.write(session.config.invocation_params.args)
