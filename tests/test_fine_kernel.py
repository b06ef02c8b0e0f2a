"""The compiled fine-plant kernel and the batched closed-form tension line: equal to the numpy
code they replaced (bit for bit; the same feasibility decisions), so training and evaluation
results do not move."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cdpr_ros.model import fine_kernel
from cdpr_ros.model.dynamics import Plant, step_fine, step_fine_numpy
from cdpr_ros.model.kinematics import jacobian, statically_feasible
from cdpr_ros.model.robot import load_robot
from cdpr_ros.model.tension_qp import feasible_interval, tension_line, tension_line_closed

ROBOT = load_robot()


def _case(robot, n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    ws = robot.workspace
    return (rng.uniform(ws.low, ws.high, (n, 3)), rng.normal(0.0, 0.5, (n, 3)),
            rng.uniform(robot.tension_min, robot.tension_max, (n, robot.n_cables)))


@pytest.mark.parametrize("n", [1, 3, fine_kernel.PARALLEL_FROM - 1, fine_kernel.PARALLEL_FROM,
                               1000, 4096])
@pytest.mark.parametrize("per_robot_mass", [False, True])
def test_kernel_equals_numpy_bit_for_bit(n: int, per_robot_mass: bool) -> None:
    p, v, t = _case(ROBOT, n, n)
    mass = np.random.default_rng(1).uniform(0.5, 2.0, (n, 1)) if per_robot_mass else None
    for dt, physics_dt in ((0.1, 1e-3), (0.01, 1e-3), (0.0137, 2e-3), (1e-4, 1e-3)):
        got = step_fine(ROBOT, p, v, t, dt, physics_dt, mass)
        want = step_fine_numpy(ROBOT, p, v, t, dt, physics_dt, mass)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        assert got[0].shape == (n, 3) and got[0].flags.c_contiguous


@pytest.mark.parametrize("n", [5, 600])
def test_kernel_other_cable_counts(n: int) -> None:
    """Three and six cables take the generic loops (serial and over the cores)."""
    anchors = ROBOT.anchors
    for extra in (anchors[:3], np.vstack([anchors, anchors[:2] * [0.5, 0.5, 1.0]])):
        robot = dataclasses.replace(ROBOT, anchors=extra)
        p, v, t = _case(robot, n, 2)
        got = step_fine(robot, p, v, t, 0.05)
        want = step_fine_numpy(robot, p, v, t, 0.05)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


def test_kernel_does_not_touch_its_inputs() -> None:
    p, v, t = _case(ROBOT, 300, 3)
    copies = [a.copy() for a in (p, v, t)]
    step_fine(ROBOT, p, v, t, 0.1)
    for a, b in zip((p, v, t), copies, strict=True):
        np.testing.assert_array_equal(a, b)


def test_plant_rollout_equals_numpy_plant(monkeypatch: pytest.MonkeyPatch) -> None:
    """A whole rollout of the batched plant (per-robot masses, resets) with the kernel and with
    the numpy integrator patched back in: the same trajectory to the last bit."""
    def rollout() -> np.ndarray:
        plant = Plant(ROBOT, 512, seed=0)
        rng = np.random.default_rng(4)
        plant.reset(rng.uniform(ROBOT.workspace.low, ROBOT.workspace.high, (512, 3)))
        plant.scale_mass(rng.uniform(0.8, 1.2, 512))
        out = []
        for _ in range(20):
            plant.step(rng.uniform(0.0, 15.0, (512, 4)), 0.1)
            out.append(plant.position.copy())
        return np.array(out)

    fast = rollout()
    monkeypatch.setattr("cdpr_ros.model.dynamics.step_fine", step_fine_numpy)
    np.testing.assert_array_equal(fast, rollout())


def test_feasibility_closed_form_decides_as_the_svd() -> None:
    """statically_feasible (closed form) against the pseudo-inverse and SVD it replaced, on
    300 000 points in and around the workspace: every decision the same."""
    rng = np.random.default_rng(0)
    ws = ROBOT.workspace
    points = rng.uniform(ws.low - 0.3, ws.high + 0.3, (300_000, 3))
    weight = -ROBOT.mass * ROBOT.gravity_vector
    t_p, k = tension_line(jacobian(ROBOT.anchors, points), np.broadcast_to(weight, points.shape))
    s_lo, s_hi = feasible_interval(t_p, k, ROBOT.tension_min, ROBOT.tension_max)
    got = statically_feasible(ROBOT, points)
    assert 0.2 < got.mean() < 0.9  # both outcomes well represented
    np.testing.assert_array_equal(got, s_lo <= s_hi + 1e-12)
    assert statically_feasible(ROBOT, points.reshape(1000, 300, 3)).shape == (1000, 300)


def test_closed_form_tension_line_matches_svd_and_flags_coplanar() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(ROBOT.workspace.low, ROBOT.workspace.high, (2000, 3))
    # at the height of the exit points the four cables are coplanar: no null vector there
    points[:10, 2] = ROBOT.anchors[0, 2]
    jac = jacobian(ROBOT.anchors, points)
    wrench = rng.normal(0.0, 5.0, (2000, 3))
    t_p, k, regular = tension_line_closed(jac, wrench)
    assert not regular[:10].any() and regular[10:].all()
    want_tp, want_k = tension_line(jac[10:], wrench[10:])
    np.testing.assert_allclose(t_p[10:], want_tp, atol=1e-9)
    signs = np.sign(np.einsum("ij,ij->i", k[10:], want_k))[:, None]
    np.testing.assert_allclose(k[10:] * signs, want_k, atol=1e-9)


def test_the_first_step_does_not_wait_for_the_compiler(tmp_path):
    """A Plant compiles (or loads) its kernel when it is made, so a simulator's first step is
    not a second's stall: in a fresh process no new signature is compiled by that step."""
    import os
    import subprocess
    import sys

    code = """
import numpy as np
from cdpr_ros.model import fine_kernel
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.robot import load_robot

plant = Plant(load_robot(), 1)
before = list(fine_kernel._serial.signatures)
plant.reset(np.array([[0.5, 0.0, 1.0]]))
plant.step(np.full((1, 4), 4.0), 0.01)
print(len(before), len(fine_kernel._serial.signatures))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)})
    assert out.returncode == 0, out.stderr[-3000:]
    before, after = map(int, out.stdout.split())
    assert before == after == 1, out.stdout
