"""Trajectories: the paper's point counts and radii, and smooth timed references."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.model.robot import load_robot
from cdpr_ros.reference.path_check import reference_error
from cdpr_ros.reference.trajectories import make_timed, waypoints


def test_circle_has_paper_points_and_radius():
    pts = waypoints("circle")
    assert pts.shape == (20, 3)
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 0.5)
    np.testing.assert_allclose(pts[:, 2], 1.0)
    np.testing.assert_allclose(pts[0], [0.5, 0.0, 1.0], atol=1e-15)
    phi = np.linspace(0, 2 * np.pi, 20)
    np.testing.assert_allclose(pts[:, 0], 0.5 * np.cos(phi))


@pytest.mark.parametrize("n, count", [(60, 60), (120, 120)])
def test_spiral1_by_hand(n, count):
    phi = np.linspace(0, 2 * np.pi, n)
    x = np.concatenate([0.15 * phi * np.cos(phi), 0.15 * 2 * np.pi * np.cos(phi),
                        0.15 * phi[::-1] * np.cos(phi)])[::3]
    y = np.concatenate([0.15 * phi * np.sin(phi), 0.15 * 2 * np.pi * np.sin(phi),
                        0.15 * phi[::-1] * np.sin(phi)])[::3]
    pts = waypoints("spiral1", n)
    assert len(pts) == count
    np.testing.assert_allclose(pts[:, 0], x, atol=1e-12)
    np.testing.assert_allclose(pts[:, 1], y, atol=1e-12)
    assert np.max(np.hypot(pts[:, 0], pts[:, 1])) == pytest.approx(0.3 * np.pi, rel=1e-9)


def test_spiral2_by_hand():
    n = 60
    phi = np.linspace(0, 2 * np.pi, n)
    a, r = 0.35, 0.45
    x = np.concatenate([(a + r * np.cos(phi)) * np.sin(phi), (a + r) * np.sin(phi),
                        (a + r * np.cos(phi[::-1])) * np.sin(phi)])[::3]
    y = np.concatenate([(a + r * np.cos(phi)) * np.cos(phi), (a + r) * np.cos(phi),
                        (a + r * np.cos(phi[::-1])) * np.cos(phi)])[::3]
    pts = waypoints("spiral2")
    assert pts.shape == (60, 3)
    np.testing.assert_allclose(pts[:, 0], x, atol=1e-12)
    np.testing.assert_allclose(pts[:, 1], y, atol=1e-12)


@pytest.mark.parametrize("name, end_point", [("circle", [0.5, 0, 1]), ("spiral1", [0, 0, 1]),
                                             ("spiral2", [0, 0.8, 1])])
def test_timed_shapes_start_at_rest_and_are_consistent(name, end_point):
    traj = make_timed(name)
    s0 = traj.sample(0.0)
    np.testing.assert_allclose(s0.position, waypoints(name)[0], atol=1e-12)
    np.testing.assert_allclose(s0.velocity, 0, atol=1e-12)
    np.testing.assert_allclose(s0.acceleration, 0, atol=1e-9)
    # velocity is the derivative of position (central difference), away from segment joins
    for t in np.linspace(0.3, traj.duration - 0.3, 23):
        h = 1e-5
        fd = (traj.sample(t + h).position - traj.sample(t - h).position) / (2 * h)
        np.testing.assert_allclose(traj.sample(t).velocity, fd, atol=1e-5)
    end = traj.sample(traj.duration + 1.0)
    assert end.final
    np.testing.assert_allclose(end.position, end_point, atol=1e-9)  # the path's true end


def test_circle_period_and_speed():
    traj = make_timed("circle", period=10.0, ramp=2.0)
    speed = np.linalg.norm(traj.sample(5.0).velocity)
    assert speed == pytest.approx(2 * np.pi * 0.5 / 10.0, rel=1e-6)
    assert traj.duration == pytest.approx(12.0)
    np.testing.assert_allclose(traj.sample(11.999).velocity, 0, atol=1e-5)  # smooth stop


def test_point_to_point_and_hold():
    traj = make_timed("point", period=2.0, start=np.zeros(3), goal=np.array([0.2, 0, 0]))
    np.testing.assert_allclose(traj.sample(1.0).position, [0.1, 0, 0])
    np.testing.assert_allclose(traj.sample(0.0).velocity, 0)
    np.testing.assert_allclose(traj.sample(3.0).position, [0.2, 0, 0])
    hold = make_timed("hold", goal=np.array([0, 0, 1.0]), period=1.0)
    assert not hold.sample(0.5).final and hold.sample(1.0).final
    with pytest.raises(ValueError, match="unknown trajectory"):
        make_timed("zigzag")


# ------------------------------------------------------------------ workspace check (issue #11)
WORKSPACE = load_robot("cdpr4").workspace
BOUNDS = "x [-1.004, 1.004], y [-1.254, 1.254], z [0.15, 3.07] m"


@pytest.mark.parametrize("name", ["circle", "spiral1", "spiral2"])
def test_paper_shapes_stay_in_the_workspace(name):
    timed = make_timed(name)
    assert reference_error(timed, None, WORKSPACE, name) is None
    assert reference_error(timed, waypoints(name), WORKSPACE, name) is None


def test_every_point_of_the_path_is_checked_not_only_the_centre():
    """Centre inside, rim outside: refused (x reaches 0.2 + 0.9 = 1.1 > 1.004)."""
    timed = make_timed("circle", centre=(0.2, 0.0, 1.0), radius=0.9)
    assert WORKSPACE.contains(np.array([0.2, 0.0, 1.0]))
    reason = reference_error(timed, None, WORKSPACE, "circle (centre, radius)")
    assert reason is not None and "circle (centre, radius) leaves the workspace" in reason
    assert BOUNDS in reason and "x [-0.7, 1.1]" in reason
    # a spiral whose outer ring only (second segment) leaves: x reaches 0.15 * 2 pi = 0.94 + 0.1
    assert reference_error(make_timed("spiral1", centre=(0.1, 0.0, 1.0)), None, WORKSPACE,
                           "s") is not None
    assert reference_error(make_timed("spiral1", centre=(0.05, 0.0, 1.0)), None, WORKSPACE,
                           "s") is None


def test_the_issues_references_are_refused():
    far = make_timed("circle", centre=(5.0, 5.0, 5.0), radius=1.9)
    assert "leaves the workspace" in reference_error(far, None, WORKSPACE, "c")
    assert reference_error(far, waypoints("circle", None, (5.0, 5.0, 5.0), 1.9), WORKSPACE,
                           "c") is not None
    low = make_timed("point", start=np.array([0.0, 0.0, 1.0]), goal=np.array([0.0, 0.0, -2.0]))
    reason = reference_error(low, None, WORKSPACE, "point")
    assert reason is not None and "[0.0, 0.0, -2.0]" in reason and BOUNDS in reason
    hold = make_timed("hold", goal=np.array([0.0, 0.0, -2.0]))
    assert reference_error(hold, None, WORKSPACE, "hold") is not None


def test_point_to_point_back_into_the_workspace_is_allowed():
    """The robot is outside (held below the floor): the way back in is not refused; a goal
    outside is, whatever the start."""
    back = make_timed("point", start=np.array([0.0, 0.0, 0.1]), goal=np.array([0.0, 0.0, 1.0]))
    assert reference_error(back, None, WORKSPACE, "p") is None
    still = make_timed("point", start=np.array([0.0, 0.0, 0.1]), goal=np.array([0, 0, 0.12]))
    assert reference_error(still, None, WORKSPACE, "p") is not None


def test_waypoint_lists_are_checked_at_every_waypoint():
    pts = waypoints("circle")
    pts[7] = [0.0, 0.0, 3.5]
    reason = reference_error(make_timed("circle"), pts, WORKSPACE, "w")
    assert reason is not None and "1 of 20 path points" in reason and "[0.0, 0.0, 3.5]" in reason
