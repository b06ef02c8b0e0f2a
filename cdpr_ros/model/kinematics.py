"""Kinematics and statics of a point-mass CDPR, batched over leading axes.

Conventions (REFERENCE.md): cable ``i`` runs from its exit point ``a_i`` to the end effector
``c``; ``l_i = c - a_i``; the Jacobian rows are the unit vectors ``S_i = l_i / |l_i|``
(shape (..., n, 3)); a tension vector ``t`` (N) exerts ``F = -J^T t`` on the mass.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linprog

from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.model.tension_qp import (
    distribute,
    feasible_interval,
    interval_point,
    tension_line,
    tension_line_closed,
    tension_line_point,
)


def cable_vectors(anchors: np.ndarray, position: np.ndarray) -> np.ndarray:
    """``c - a_i`` for every cable: position (..., 3) -> (..., n, 3)."""
    return position[..., None, :] - anchors


def cable_lengths(anchors: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Inverse kinematics: straight-line cable lengths (m), (..., 3) -> (..., n)."""
    return np.linalg.norm(cable_vectors(anchors, position), axis=-1)


def jacobian(anchors: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Unit vectors from each exit point to the end effector, (..., 3) -> (..., n, 3)."""
    vec = cable_vectors(anchors, position)
    return vec / np.linalg.norm(vec, axis=-1, keepdims=True)


def cable_force(jac: np.ndarray, tensions: np.ndarray) -> np.ndarray:
    """Net cable force on the mass, ``-J^T t``: (..., n, 3), (..., n) -> (..., 3)."""
    return -np.einsum("...ij,...i->...j", jac, tensions)


def distribute_tensions(
    robot: RobotDescription, position: np.ndarray, force: np.ndarray, clip: bool = True
) -> np.ndarray:
    """Cable tensions producing ``force`` (N) on the mass, as near mid-range as the limits allow.

    Minimises ``|t - t_mid|`` subject to ``-J^T t = force`` and the tension limits. For four
    cables this is closed form and vectorized (a line of solutions, clipped to its feasible
    interval); for other counts the QP of :func:`~cdpr_ros.model.tension_qp.distribute` per
    position (equality exact). Where ``force`` is not feasible: with ``clip``, for four cables
    the nearest-mid solution clipped to the limits, for other counts the tensions of the
    nearest feasible force; without ``clip``, the nearest-mid solution ignoring the limits.
    Batched over leading axes of ``position`` and ``force``.
    """
    position = np.asarray(position, dtype=np.float64)
    force = np.broadcast_to(np.asarray(force, dtype=np.float64), position.shape)
    lo, hi = robot.tension_min, robot.tension_max
    mid = 0.5 * (lo + hi)
    if robot.n_cables == 4 and position.shape == (3,):
        one = distribute_point4(robot.anchors.tolist(), position.tolist(), force.tolist(),
                                lo, hi, clip)
        if one is not None:
            return np.array(one)
    jac = jacobian(robot.anchors, position)
    if robot.n_cables == 4:
        t_p, k = tension_line(jac, force)
        s_mid = np.einsum("...i,...i->...", mid - t_p, k)
        s_lo, s_hi = feasible_interval(t_p, k, lo, hi)
        s = np.where(s_lo <= s_hi, np.clip(s_mid, s_lo, np.maximum(s_lo, s_hi)), s_mid)
        t = t_p + s[..., None] * k
    else:
        n = robot.n_cables
        flat_j = jac.reshape(-1, n, 3)
        flat_f = force.reshape(-1, 3)
        out = np.empty((len(flat_j), n))
        for i, (j, f) in enumerate(zip(flat_j, flat_f, strict=True)):
            result = distribute(j, f, lo, hi, mid)
            if result.feasible or clip:
                out[i] = result.tensions
            else:  # nearest mid on the plane of solutions: mid + pinv(A) (f - A mid)
                a = -j.T
                out[i] = mid + np.linalg.lstsq(a, f - a @ np.full(n, mid), rcond=None)[0]
        t = out.reshape(jac.shape[:-1])
    return np.clip(t, lo, hi) if clip else t


def distribute_point4(anchors: list[list[float]], position: list[float], force: list[float],
                      lo: float, hi: float, clip: bool) -> list[float] | None:
    """:func:`distribute_tensions` for four cables and one position, in plain floats (the
    controllers' per-command path: no numpy call); None where the cables are nearly coplanar
    (the numpy path then). Equal to the numpy path to round-off (tests/test_fast_paths.py)."""
    x, y, z = position
    jac = []
    for ax, ay, az in anchors:
        dx, dy, dz = x - ax, y - ay, z - az
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        jac.append([dx / length, dy / length, dz / length])
    line = tension_line_point(jac, force)
    if line is None:
        return None
    (p0, p1, p2, p3), (k0, k1, k2, k3) = line
    mid = 0.5 * (lo + hi)
    s = (mid - p0) * k0 + (mid - p1) * k1 + (mid - p2) * k2 + (mid - p3) * k3
    s_lo, s_hi = interval_point(line[0], line[1], [lo] * 4, [hi] * 4)
    if s_lo <= s_hi:  # nearest mid-range within the limits, else nearest mid-range
        s = s_lo if s < s_lo else s_hi if s > s_hi else s
    t = [p0 + s * k0, p1 + s * k1, p2 + s * k2, p3 + s * k3]
    return [lo if v < lo else hi if v > hi else v for v in t] if clip else t


def static_tensions(robot: RobotDescription, position: np.ndarray) -> np.ndarray:
    """Tensions that hold the mass at rest at ``position`` (gravity compensation)."""
    weight = -robot.mass * robot.gravity_vector  # force the cables must supply
    return distribute_tensions(robot, position, np.broadcast_to(weight, np.shape(position)))


def wrench_feasible(
    robot: RobotDescription, position: np.ndarray, force: np.ndarray, tol: float = 1e-9
) -> bool:
    """Whether some tensions within limits produce exactly ``force`` at ``position`` (LP)."""
    jac = jacobian(robot.anchors, np.asarray(position, dtype=np.float64))
    n = robot.n_cables
    res = linprog(
        c=np.zeros(n),
        A_eq=-jac.T,
        b_eq=np.asarray(force, dtype=np.float64),
        bounds=[(robot.tension_min, robot.tension_max)] * n,
        method="highs",
    )
    if res.status != 0:
        return False
    return bool(np.allclose(-jac.T @ res.x, force, atol=max(tol, 1e-7)))


def statically_feasible(robot: RobotDescription, position: np.ndarray) -> np.ndarray:
    """Whether the mass can be held at rest at each ``position`` (..., 3) within the limits.

    With one redundant cable (n = 4 in 3-D) the tensions that balance gravity form a line
    ``t_p + s k`` and the test is a closed-form interval intersection, vectorized
    (:func:`tension_line_closed`: the same decisions as the pseudo-inverse and SVD it replaced,
    tested on a million points, at a tenth of the cost); otherwise one LP per position.
    """
    position = np.asarray(position, dtype=np.float64)
    weight = -robot.mass * robot.gravity_vector
    if robot.n_cables != 4:
        flat = position.reshape(-1, 3)
        out = np.array([wrench_feasible(robot, q, weight) for q in flat], dtype=bool)
        return out.reshape(position.shape[:-1])
    flat = position.reshape(-1, 3)
    jac = jacobian(robot.anchors, flat)
    wrench = np.broadcast_to(weight, flat.shape)
    t_p, k, regular = tension_line_closed(jac, wrench)
    if not np.all(regular):  # nearly coplanar cables: the SVD there
        t_p[~regular], k[~regular] = tension_line(jac[~regular], wrench[~regular])
    s_lo, s_hi = feasible_interval(t_p, k, robot.tension_min, robot.tension_max)
    return (s_lo <= s_hi + 1e-12).reshape(position.shape[:-1])


def sample_feasible(robot: RobotDescription, rng: np.random.Generator, k: int,
                    margin: float = 0.0) -> np.ndarray:
    """``k`` points (k, 3) drawn uniformly in the workspace, ``margin`` (m) in from its faces,
    where the mass can be held at rest (rejection sampling over :func:`statically_feasible`)."""
    ws = robot.workspace
    out = np.empty((0, 3))
    while len(out) < k:
        cand = rng.uniform(ws.low + margin, ws.high - margin, (2 * (k - len(out)) + 4, 3))
        out = np.concatenate([out, cand[statically_feasible(robot, cand)]])
    return out[:k]
