"""run_node's exit status: an error while running is status 1 with one line; one the
executor raises once the node was told to stop (the context shut down) is not an error."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

NODE = '''
import rclpy
from rclpy.node import Node
from cdpr_ros.ros.runner import run_node

class Failing(Node):
    def __init__(self):
        super().__init__("failing")
        self.create_timer(0.05, self.tick)

    def tick(self):
        if {shutdown}:
            self.context.try_shutdown()  # what rclpy's SIGINT / SIGTERM handler does
        raise RuntimeError("Unable to convert call argument '0' to Python object")

raise SystemExit(run_node(Failing, ["failing"]))
'''


def run(shutdown: bool, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", NODE.format(shutdown=shutdown)], env=env,
                          capture_output=True, text=True, timeout=60)


def test_an_error_raised_while_shutting_down_exits_0_with_a_note(ros_env):
    result = run(True, ros_env)
    assert result.returncode == 0, result.stderr
    assert "[failing] note: Unable to convert call argument '0' to Python object (raised " \
           "while shutting down)" in result.stderr


def test_an_error_while_running_exits_1_with_one_line(ros_env):
    result = run(False, ros_env)
    assert result.returncode == 1, result.stderr
    assert result.stderr.strip().splitlines()[-1] == \
        "[failing] error: Unable to convert call argument '0' to Python object"
