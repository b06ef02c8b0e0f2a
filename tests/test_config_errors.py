"""Start-up errors name the file, required robot fields are required, and references that
leave the workspace are refused (issue #11). Real node processes over real DDS."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml
from _dds_log import node_lines

from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, executable, wait_until
from cdpr_ros.paths import config_dir

pytestmark = pytest.mark.ros

BOUNDS = "workspace x [-1.004, 1.004], y [-1.254, 1.254], z [0.15, 3.07] m"


def run(name: str, env: dict[str, str], *ros_args: str) -> subprocess.CompletedProcess:
    """Start ``name`` with ``--ros-args ros_args``; it must exit by itself (start-up error)."""
    return subprocess.run([str(executable(name)), "--ros-args", *ros_args], env=env,
                          capture_output=True, text=True, timeout=60)


def error_lines(out: subprocess.CompletedProcess) -> list[str]:
    return [line for line in node_lines(out.stderr) if "error" in line.lower()]


@pytest.mark.parametrize("node", ["sim_node", "pid_controller", "trajectory_publisher"])
def test_a_robot_yaml_without_tension_max_is_refused_naming_the_file(node, tmp_path, ros_env):
    """It used to start silently with 15 N (and 1 kg, a [-1, 1]^3 box for the others)."""
    data = yaml.safe_load((config_dir() / "robot_cdpr4.yaml").read_text())
    del data["tension_max"]
    robot = tmp_path / "robot_partial.yaml"
    robot.write_text(yaml.safe_dump(data))
    out = run(node, ros_env, "-p", f"robot:={robot}")
    assert out.returncode == 1, out.stderr
    lines = error_lines(out)
    assert len(lines) == 1, out.stderr
    assert str(robot) in lines[0] and "'tension_max'" in lines[0], lines[0]


@pytest.mark.parametrize("node, param, value", [
    ("trajectory_publisher", "rate", "fast"),
    ("pid_controller", "control_rate", "fast"),
    ("sim_node", "state_rate", [1, 2]),
])
def test_a_wrong_type_in_a_params_file_names_the_file_and_parameter(node, param, value,
                                                                   tmp_path, ros_env):
    params = tmp_path / f"{node}_bad.yaml"
    params.write_text(yaml.safe_dump({node: {"ros__parameters": {param: value}}}))
    out = run(node, ros_env, "--params-file", str(params))
    assert out.returncode == 1, out.stderr
    lines = error_lines(out)
    assert len(lines) == 1, out.stderr
    assert str(params) in lines[0] and f"'{param}'" in lines[0], lines[0]


@pytest.mark.parametrize("params, names", [
    ({"trajectory": "point", "goal": [0.0, 0.0, -2.0]}, "goal [0.0, 0.0, -2.0]"),
    ({"trajectory": "hold", "goal": [0.0, 0.0, -2.0]}, "goal [0.0, 0.0, -2.0]"),
    ({"centre": [5.0, 5.0, 5.0], "radius": 1.9}, "centre [5.0, 5.0, 5.0], radius 1.9"),
    ({"centre": [0.2, 0.0, 1.0], "radius": 0.9, "mode": "waypoint"}, "centre [0.2, 0.0, 1.0]"),
])
def test_a_reference_leaving_the_workspace_is_refused_at_start_up(params, names, ros_env):
    args = [a for k, v in params.items()
            for a in ("-p", f"{k}:={yaml.safe_dump(v, default_flow_style=True).strip()}")]
    out = run("trajectory_publisher", ros_env, *args)
    assert out.returncode == 1, out.stderr
    lines = error_lines(out)
    assert len(lines) == 1 and "leaves the workspace" in lines[0], out.stderr
    assert names in lines[0] and BOUNDS in lines[0], lines[0]


def test_a_reference_leaving_the_workspace_is_refused_at_run_time(tmp_path, ros_env):
    """The issue's three values, one at a time; the parameters stay as they were."""
    with Graph() as graph, GraphClient() as client:
        graph.add(NodeProcess("trajectory_publisher", env=ros_env, log_dir=tmp_path,
                              params={"running": False}))
        tp = "trajectory_publisher"
        wait_until(lambda: client.get_parameters(tp, ["running"], timeout=30.0) == [False],
                   60.0, "trajectory_publisher up", graph)
        for change in ({"centre": [5.0, 5.0, 5.0]}, {"radius": 1.9}, {"trajectory": "point"},
                       {"goal": [0.0, 0.0, -2.0]}):
            [(ok, reason)] = client.set_parameters(tp, change)
            if "trajectory" in change:  # to the default goal, inside: accepted
                assert ok, reason
                continue
            assert not ok and "leaves the workspace" in reason and BOUNDS in reason, reason
        assert client.get_parameters(tp, ["trajectory", "centre", "radius", "goal"]) == [
            "point", [0.0, 0.0, 1.0], 0.0, [0.3, 0.3, 1.2]]
        assert client.set_parameters(tp, {"goal": [0.0, 0.0, 0.5]}) == [(True, "")]  # inside
        graph.check_running()


def test_the_shipped_robots_load():
    from cdpr_ros.model.robot import load_robot

    for name in ("cdpr4", "cdpr8"):
        assert load_robot(name).tension_max == 15.0
    assert Path(config_dir() / "robot_cdpr4.yaml").is_file()
