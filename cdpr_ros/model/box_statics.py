"""Static equilibrium of a rigid end effector hung on tension-controlled cables.

The body's centre of mass is held at ``p`` with orientation ``R``; cable ``i`` is tied at
``b_i`` (body frame), at ``a_i = p + R b_i`` in the world, and pulls towards its exit point
``A_i`` along ``u_i = (A_i - a_i) / L_i`` with tension ``t_i``. Rest needs six equations

    sum_i t_i u_i = -m g               (force)
    sum_i (R b_i) x t_i u_i = 0        (moment about the centre of mass)

in seven unknowns (``R``: 3, ``t``: 4) with ``t`` inside ``[tension_min, tension_max]``: a
one-parameter family per position (:func:`equilibrium` picks one by a rule).

Held tensions are conservative: ``V(p, R) = m g z + sum_i t_i L_i(p, R)`` (``dL_i/da_i =
-u_i``), so the equations above are ``grad V = 0`` and a rest is stable under constant
tensions where the Hessian of ``V`` is positive definite (:func:`stiffness`). With the cable
directions frozen (cables long against the body: ``|b| / L`` ~ 2 %), ``V(R) = -sum_i f_i .
(R b_i) = -tr(R M)`` with ``M = sum_i b_i f_i^T``: for *any* tensions on the point mass's line
``t_p + s k`` the orientation with zero moment that is stable is the Procrustes maximiser of
``tr(R M)`` (:func:`procrustes`); the exact rest is found from there (``scipy`` SLSQP on the
six equations). So where the point mass can be held, every attachment geometry has a family of
rests; what differs is how far they tilt and how stiff (how fast) the orientation is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize

from cdpr_ros.model.kinematics import jacobian
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.model.tension_qp import feasible_interval, tension_line

RULES = ("upright", "margin", "mid")
"""How one rest of the family is picked: ``upright`` the least tilt (ties: nearest mid-range
tensions), ``margin`` the most margin to both tension limits, ``mid`` the tensions nearest
mid-range (what the point-mass controllers distribute to)."""
NEUTRAL_TOL = 1e-6  # N m / rad (or N/m): an eigenvalue of the Hessian this small is neutral


# ------------------------------------------------------------------ rotations
def hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (rad, Rodrigues)."""
    w = np.asarray(w, dtype=np.float64)
    angle = float(np.linalg.norm(w))
    k = hat(w)
    if angle < 1e-9:
        return np.eye(3) + k + 0.5 * k @ k
    return (np.eye(3) + np.sin(angle) / angle * k
            + (1.0 - np.cos(angle)) / angle**2 * k @ k)


def log_so3(rot: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix (angle in [0, pi])."""
    cos = np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    vee = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if angle < 1e-7:
        return 0.5 * vee
    if np.pi - angle < 1e-5:  # near a half turn: the axis from R + I
        sym = (rot + np.eye(3)) / 2.0
        axis = sym[int(np.argmax(np.diag(sym)))]
        axis = axis / np.linalg.norm(axis)
        if vee @ axis < 0:
            axis = -axis
        return angle * axis
    return angle / (2.0 * np.sin(angle)) * vee


def quat_of(rot: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z), w >= 0, of a rotation matrix."""
    w = log_so3(rot)
    angle = float(np.linalg.norm(w))
    axis = w / angle if angle > 0 else np.array([0.0, 0.0, 1.0])
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def rot_of_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body to world) of a quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def tilt_angle(rot: np.ndarray) -> float:
    """Angle (rad) between the body's z axis and the world's."""
    return float(np.arccos(np.clip(rot[2, 2], -1.0, 1.0)))


def procrustes(m: np.ndarray) -> np.ndarray:
    """The rotation maximising ``tr(R m)`` (``m = U S V^T``: ``R = V diag(1, 1, d) U^T``)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


# ------------------------------------------------------------------ the wrench
def wrench_matrix(anchors: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                  attachments: np.ndarray) -> np.ndarray:
    """(6, n): column ``i`` is the force ``u_i`` and moment ``r_i x u_i`` (about the centre
    of mass, world frame) of a unit tension in cable ``i``."""
    r = attachments @ rotation.T  # (n, 3) world offsets of the attachments
    d = anchors - (position + r)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    return np.vstack([u.T, np.cross(r, u).T])


def weight_wrench(robot: RobotDescription) -> np.ndarray:
    """The wrench the cables must supply at rest: ``[-m g; 0]``."""
    return np.concatenate([-robot.mass * robot.gravity_vector, np.zeros(3)])


def potential(robot: RobotDescription, attachments: np.ndarray, tensions: np.ndarray,
              position: np.ndarray, rotation: np.ndarray) -> float:
    """``V = m g z + sum t_i L_i`` (J, up to a constant) under constant tensions."""
    r = attachments @ rotation.T
    lengths = np.linalg.norm(robot.anchors - (position + r), axis=1)
    return float(-robot.mass * robot.gravity_vector @ position + tensions @ lengths)


def stiffness(robot: RobotDescription, attachments: np.ndarray, tensions: np.ndarray,
              position: np.ndarray, rotation: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Hessian (6 x 6) of :func:`potential` in (position, rotation vector applied on the left)
    at a rest, by central differences of its gradient ``w - A t``."""
    w = weight_wrench(robot)

    def grad(x: np.ndarray) -> np.ndarray:
        a = wrench_matrix(robot.anchors, position + x[:3], exp_so3(x[3:]) @ rotation,
                          attachments)
        return w - a @ tensions

    hess = np.empty((6, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = step
        hess[:, j] = (grad(e) - grad(-e)) / (2 * step)
    return 0.5 * (hess + hess.T)


# ------------------------------------------------------------------ the rests
@dataclass(frozen=True)
class Equilibrium:
    """A rest at ``position``: ``rotation`` (body to world), ``tensions`` (N), tilt (rad),
    the least margin to a tension limit (N), the force and moment residuals (N, N m), the
    Hessian's eigenvalues (translation and rotation blocks' Schur-coupled, ascending), whether
    it is stable under those tensions held, and the orientation's natural frequencies (Hz,
    body alone, ascending; 0 where neutral)."""

    position: np.ndarray
    rotation: np.ndarray
    tensions: np.ndarray
    tilt: float
    margin: float
    residual: float
    eigenvalues: np.ndarray
    stable: bool
    neutral: int
    frequencies_hz: np.ndarray

    @property
    def quaternion(self) -> np.ndarray:
        return quat_of(self.rotation)


def _point_line(robot: RobotDescription, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    jac = jacobian(robot.anchors, position[None])[0]
    t_p, k = tension_line(jac, -robot.mass * robot.gravity_vector)
    if k.sum() < 0:
        k = -k
    return t_p, k


def _frozen_rotation(attachments: np.ndarray, forces: np.ndarray,
                     start: np.ndarray | None = None) -> np.ndarray:
    """Stable orientation for forces of frozen direction (Procrustes); where ``M`` is
    rank-deficient (a neutral direction: one tie point) the one nearest ``start``."""
    m = attachments.T @ forces
    sv = np.linalg.svd(m, compute_uv=False)
    if sv[1] > 1e-9 * max(sv[0], 1e-300):
        return procrustes(m)
    ref = np.eye(3) if start is None else start
    return procrustes(m + 1e-6 * max(sv[0], 1.0) * ref.T)  # the nearest of the neutral set


def _objective(rule: str, robot: RobotDescription, n: int) -> Callable[[np.ndarray], float]:
    mid = 0.5 * (robot.tension_min + robot.tension_max)
    span = robot.tension_max - robot.tension_min
    eps = 1e-6 / span**2

    def f(x: np.ndarray) -> float:
        t = x[3:3 + n]
        if rule == "mid":
            return float(np.sum((t - mid) ** 2) / span**2)
        if rule == "margin":
            return float(-x[-1] / span + eps * np.sum((t - mid) ** 2))
        rot = exp_so3(x[:3])
        return float(1.0 - rot[2, 2] + eps * np.sum((t - mid) ** 2))
    return f


def equilibrium(robot: RobotDescription, position: np.ndarray,
                attachments: np.ndarray | None = None, rule: str = "upright",
                start: np.ndarray | None = None) -> Equilibrium | None:
    """The rest at ``position`` picked by ``rule`` (:data:`RULES`), or None where no tensions
    within the limits hold the body there (the point mass's test, then the exact one).

    ``attachments`` (n, 3) default the robot's; the solve starts at the frozen-direction rest
    (:func:`procrustes` for the rule's tensions on the point-mass line) and is refined on the
    exact equations by SLSQP in (rotation vector, tensions)."""
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
    position = np.asarray(position, dtype=np.float64)
    n = robot.n_cables
    if n != 4:
        raise ValueError(f"box statics are for 4 cables, the robot has {n}")
    b = robot.mechanics.end_effector.attachment_points(n) if attachments is None \
        else np.asarray(attachments, dtype=np.float64)
    lo, hi = robot.tension_min, robot.tension_max
    t_p, k = _point_line(robot, position)
    s_lo, s_hi = (float(v) for v in feasible_interval(t_p, k, lo, hi))
    if not s_lo <= s_hi + 1e-12:
        return None
    mid = 0.5 * (lo + hi)
    w = weight_wrench(robot)
    if np.allclose(b, b[0], atol=1e-12, rtol=0.0):
        # one tie point c: R c along the cables' net force (up), the least rotation that
        # does it; the tensions are the point mass's at the tie point (exact)
        rot0 = _align(b[0], w[:3])
        tie = position + rot0 @ b[0]
        t_p, k = _point_line(robot, tie)
        s_lo, s_hi = (float(v) for v in feasible_interval(t_p, k, lo, hi))
        if not s_lo <= s_hi + 1e-12:
            return None
        return _finish(robot, b, position, rot0, t_p + _rule_s(t_p, k, s_lo, s_hi, lo, hi,
                                                               rule) * k)
    jac = jacobian(robot.anchors, position[None])[0]
    directions = -jac  # towards the exit points

    def frozen(s: float) -> np.ndarray:
        return _frozen_rotation(b, (t_p + s * k)[:, None] * directions, start)

    grid = np.linspace(s_lo, s_hi, 41) if s_hi > s_lo else np.array([s_lo])
    if rule in ("mid", "margin"):
        s0 = _rule_s(t_p, k, s_lo, s_hi, lo, hi, rule)
    else:
        tilts = [tilt_angle(frozen(s)) + 1e-9 * (s - k @ (mid - t_p)) ** 2 for s in grid]
        s0 = float(grid[int(np.argmin(tilts))])
    rot0 = frozen(s0)
    t0 = t_p + s0 * k
    x0 = np.concatenate([np.zeros(3), t0, [np.min(np.minimum(t0 - lo, hi - t0))]])

    def rotation(x: np.ndarray) -> np.ndarray:
        return exp_so3(x[:3]) @ rot0

    def balance(x: np.ndarray) -> np.ndarray:
        return wrench_matrix(robot.anchors, position, rotation(x), b) @ x[3:3 + n] - w

    constraints = [{"type": "eq", "fun": balance}]
    if rule == "margin":
        constraints.append({"type": "ineq", "fun": lambda x: np.concatenate(
            [x[3:3 + n] - lo - x[-1], hi - x[3:3 + n] - x[-1]])})
    base = _objective(rule, robot, n)

    def objective(x: np.ndarray) -> float:
        if rule != "upright":
            return base(x)
        return base(np.concatenate([log_so3(rotation(x)), x[3:]]))  # tilt of the rotation
    bounds = [(-0.3, 0.3)] * 3 + [(lo, hi)] * n + [(None, None)]  # near the frozen rest
    res = minimize(objective, x0, method="SLSQP", bounds=bounds, constraints=constraints,
                   options={"ftol": 1e-14, "maxiter": 100})
    x = res.x if np.all(np.isfinite(res.x)) else x0
    if not (np.all(np.isfinite(res.x)) and np.linalg.norm(balance(x)) < 1e-9):
        # a neutral direction (one tie point: no moment about the line through it) leaves
        # the constraints dependent and SLSQP stuck: the nearest exact rest to the start
        fit = least_squares(lambda z: balance(np.concatenate([z, [0.0]])), x0[:-1],
                            bounds=([-0.3] * 3 + [lo] * n, [0.3] * 3 + [hi] * n),
                            xtol=1e-15, ftol=1e-15, gtol=1e-15)
        x = np.concatenate([fit.x, [0.0]])
    return _finish(robot, b, position, rotation(x), x[3:3 + n])


def _align(c: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The least rotation taking ``c`` onto the direction of ``up`` (identity for c = 0)."""
    size = float(np.linalg.norm(c))
    if size == 0.0:
        return np.eye(3)
    a, z = c / size, up / np.linalg.norm(up)
    axis = np.cross(a, z)
    sin, cos = float(np.linalg.norm(axis)), float(a @ z)
    if sin < 1e-12:
        if cos > 0:
            return np.eye(3)
        other = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = np.cross(a, other)
        return exp_so3(np.pi * axis / np.linalg.norm(axis))
    return exp_so3(axis / sin * np.arctan2(sin, cos))


def _rule_s(t_p: np.ndarray, k: np.ndarray, s_lo: float, s_hi: float, lo: float, hi: float,
            rule: str) -> float:
    """The point on the tension line ``t_p + s k`` (s in [s_lo, s_hi]) that ``mid`` (nearest
    mid-range) or ``margin`` (most margin to both limits) picks; ``upright``'s tie-break is
    ``mid``."""
    if rule != "margin":
        return float(np.clip(k @ (0.5 * (lo + hi) - t_p), s_lo, s_hi))
    # the least margin is concave piecewise linear in s: its maximum is at a crossing
    cands = [s_lo, s_hi]
    slopes = np.concatenate([k, -k])
    offsets = np.concatenate([t_p - lo, hi - t_p])
    for i in range(len(slopes)):
        for j in range(i + 1, len(slopes)):
            if abs(slopes[i] - slopes[j]) > 1e-12:
                s = (offsets[j] - offsets[i]) / (slopes[i] - slopes[j])
                if s_lo <= s <= s_hi:
                    cands.append(float(s))
    values = [float(np.min(offsets + slopes * s)) for s in cands]
    return cands[int(np.argmax(values))]


def _finish(robot: RobotDescription, b: np.ndarray, position: np.ndarray, rot: np.ndarray,
            tensions: np.ndarray) -> Equilibrium | None:
    """The :class:`Equilibrium` of a solved rest (None where it does not balance)."""
    lo, hi = robot.tension_min, robot.tension_max
    u, _, vt = np.linalg.svd(rot)
    rot = u @ vt
    tensions = np.clip(tensions, lo, hi)
    residual = float(np.linalg.norm(wrench_matrix(robot.anchors, position, rot, b) @ tensions
                                    - weight_wrench(robot)))
    if residual > 1e-6:
        return None
    hess = stiffness(robot, b, tensions, position, rot)
    eig = np.linalg.eigvalsh(hess)
    neutral = int(np.sum(np.abs(eig) <= NEUTRAL_TOL))
    stable = bool(np.all(eig > -NEUTRAL_TOL))
    return Equilibrium(position, rot, tensions, tilt_angle(rot),
                       float(np.min(np.minimum(tensions - lo, hi - tensions))), residual, eig,
                       stable, neutral,
                       orientation_frequencies(robot, hess, rot))


def orientation_frequencies(robot: RobotDescription, hess: np.ndarray,
                            rotation: np.ndarray) -> np.ndarray:
    """Natural frequencies (Hz) of the rotational modes of ``M q'' = -K q`` (``M`` the body's
    mass and world-frame inertia, ``K`` the Hessian), the three with the most rotation."""
    inertia = robot.mechanics.end_effector.principal_inertia(robot.mass)
    mass = np.zeros((6, 6))
    mass[:3, :3] = robot.mass * np.eye(3)
    mass[3:, 3:] = rotation @ np.diag(inertia) @ rotation.T
    chol = np.linalg.cholesky(mass)
    inv = np.linalg.inv(chol)
    vals, vecs = np.linalg.eigh(inv @ hess @ inv.T)
    modes = inv.T @ vecs
    rot_share = np.sum(modes[3:] ** 2 * np.diag(mass)[3:, None], axis=0) / np.sum(
        modes**2 * np.diag(mass)[:, None], axis=0)
    pick = np.argsort(-rot_share)[:3]
    return np.sort(np.sqrt(np.maximum(vals[pick], 0.0)) / (2 * np.pi))
