"""Static rests of a box end effector (cdpr_ros.model.box_statics): balance, limits, the point
mass's case, stability and the tilt of the issue's corner geometry."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.evaluation.box_statics_table import (
    GEOMETRIES,
    box_robot,
    box_statics,
    box_statics_markdown,
)
from cdpr_ros.model.box_statics import (
    equilibrium,
    exp_so3,
    log_so3,
    procrustes,
    weight_wrench,
    wrench_matrix,
)
from cdpr_ros.model.kinematics import static_tensions

POINTS = [np.array(p) for p in [(0.0, 0.0, 1.0), (0.5, 0.0, 1.0), (0.9, 0.9, 1.0),
                                (-0.6, 0.4, 2.2)]]


@pytest.mark.parametrize("geometry", ["corners_top", "eye_bolt", "square_2cm_top",
                                      "corners_mid"])
@pytest.mark.parametrize("rule", ["upright", "mid", "margin"])
def test_rest_balances_within_limits(geometry: str, rule: str) -> None:
    robot = box_robot(GEOMETRIES[geometry][1])
    for p in POINTS:
        eq = equilibrium(robot, p, rule=rule)
        assert eq is not None, (geometry, rule, p)
        a = wrench_matrix(robot.anchors, p, eq.rotation, robot.mechanics.end_effector
                          .attachment_points(4))
        assert np.linalg.norm(a @ eq.tensions - weight_wrench(robot)) < 1e-8
        assert np.all(eq.tensions >= robot.tension_min - 1e-12)
        assert np.all(eq.tensions <= robot.tension_max + 1e-12)
        assert eq.stable
        assert np.allclose(eq.rotation @ eq.rotation.T, np.eye(3), atol=1e-12)


def test_point_mass_is_static_tensions() -> None:
    robot = box_robot(GEOMETRIES["point_com"][1])
    for p in POINTS:
        eq = equilibrium(robot, p, rule="mid")
        assert eq is not None
        assert np.allclose(eq.tensions, static_tensions(robot, p), atol=1e-9)
        assert eq.tilt == 0.0 and eq.neutral == 3  # every orientation is a rest


def test_eye_bolt_hangs_upright_with_the_point_mass_tensions_at_the_bolt() -> None:
    robot = box_robot(GEOMETRIES["eye_bolt"][1])
    for p in POINTS:
        eq = equilibrium(robot, p, rule="mid")
        assert eq is not None and eq.tilt < 1e-12 and eq.neutral == 1  # yaw is free
        assert np.allclose(eq.tensions, static_tensions(robot, p + [0, 0, 0.05]), atol=1e-9)
        assert np.all(eq.frequencies_hz[1:] > 2.5)  # the swing: sqrt(m g h / I) / 2 pi


def test_corner_box_tilts_at_the_circle_and_the_bottom_corners_turn_it_over() -> None:
    robot = box_robot(GEOMETRIES["corners_top"][1])
    eq = equilibrium(robot, np.array([0.5, 0.0, 1.0]), rule="mid")
    assert eq is not None
    assert 16.5 < np.degrees(eq.tilt) < 17.5  # measured 17.05 deg
    # the frozen-direction (Procrustes) rest is within a degree of the exact one
    b = robot.mechanics.end_effector.attachment_points(4)
    d = robot.anchors - (eq.position + b @ eq.rotation.T)
    frozen = procrustes(b.T @ (eq.tensions[:, None] * d / np.linalg.norm(d, axis=1)[:, None]))
    assert np.degrees(np.linalg.norm(log_so3(frozen @ eq.rotation.T))) < 1e-6
    low = box_robot(GEOMETRIES["corners_bottom"][1])
    flipped = equilibrium(low, np.array([0.0, 0.0, 1.0]), rule="mid")
    assert flipped is not None and np.degrees(flipped.tilt) > 179.0


def test_rotation_helpers_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, 3.1) / np.linalg.norm(w)
        assert np.allclose(log_so3(exp_so3(w)), w, atol=1e-9)


def test_table_on_a_small_grid() -> None:
    data = box_statics(n_space=1, n_plane=2, geometries=["corners_top", "eye_bolt"])
    rows = {r["geometry"]: r for r in data["rows"]}
    assert rows["eye_bolt"]["plane_mid"]["max_tilt_deg"] < 1e-9
    assert rows["corners_top"]["plane_mid"]["max_tilt_deg"] > 30.0  # (0.95, 0.95, 1): 40 deg
    assert rows["corners_top"]["plane_mid"]["with_rest"] == 4
    assert "corners_top" in box_statics_markdown(data)
    with pytest.raises(ValueError, match="unknown geometries"):
        box_statics(geometries=["nope"])


def test_mujoco_box_stays_at_the_rest_and_swings_about_it_from_upright() -> None:
    """The independent check: the MuJoCo plant started at the computed rest with its tensions
    held does not move; started upright under the same tensions it swings about the rest
    (undamped: 0 to twice its tilt, the lead's '33 deg' at (0.5, 0, 1))."""
    from cdpr_ros.model.box_statics import rot_of_quat
    from cdpr_ros.model.mujoco_plant import MujocoPlant

    robot = box_robot(GEOMETRIES["corners_top"][1])
    p = np.array([0.5, 0.0, 1.0])
    eq = equilibrium(robot, p, rule="mid")
    assert eq is not None
    plant = MujocoPlant(robot, 1)
    plant.reset(p[None], orientation=eq.quaternion)
    angles = []
    for _ in range(200):
        plant.step(eq.tensions[None], 0.01)
        angles.append(np.linalg.norm(log_so3(rot_of_quat(plant.orientation[0]) @ eq.rotation.T)))
    assert np.degrees(max(angles)) < 1e-3  # measured 0.0000 deg
    assert np.linalg.norm(plant.position[0] - p) < 1e-5
    plant.reset(p[None])
    tilts = []
    for _ in range(200):
        plant.step(eq.tensions[None], 0.01)
        tilts.append(np.degrees(plant.tilt[0]))
    assert 2 * np.degrees(eq.tilt) - 1.0 < max(tilts) < 2 * np.degrees(eq.tilt) + 1.0  # 34.0
