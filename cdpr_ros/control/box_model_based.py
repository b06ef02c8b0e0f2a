"""Model-based control of a rigid end effector (a box) on four cables: gain-scheduled LQR.

Four tensions cannot set six wrench components: they set the force (3) and one moment, and
the box's orientation settles where the moments of the tensions about its centre balance (the
rests of :mod:`cdpr_ros.model.box_statics`). Under tension control nothing damps the swing
about that rest (2-5 Hz for corner attachments; no air damping in the model), so a
point-mass controller that ignores it leaves the box swinging or turns it over. Here, every
period of ``dt``:

1. **Reference rest.** The cables must supply ``F = m (a_ref - g)`` at ``p_ref``; the tensions
   ``t_ff`` on the point mass's tension line nearest mid-range, and the orientation
   ``R_ref`` where their moments balance with those force directions (:func:`procrustes` of
   ``M = sum b_i f_i^T``), refined twice with the cable directions at the attachments.
2. **Linearisation** of the rigid-body dynamics about (``p_ref``, ``R_ref``, ``t_ff``):
   ``M_eff q'' = A(q) t + m g`` with ``A`` the 6 x 4 wrench matrix (forces and moments of unit
   tensions), ``M_eff`` the body's mass and inertia plus each drum's reflected mass
   ``drum_inertia / drum_radius^2`` along its cable (``+ m_d A A^T``: a drum accelerates with
   its cable's length). ``dA t / dq`` by central differences; the 12-state system (position,
   rotation vector, their rates) discretised with the zero-order hold of ``dt`` (exact for
   the linear model: a 3-5 Hz mode sampled at 10 Hz is inside it).
3. **LQR**: the discrete Riccati gain ``K`` for ``Q = diag(q_pos, q_rot, q_vel, q_rate)``,
   ``R = r I``; ``t = t_ff - K x`` with ``x`` the error to (``p_ref``, ``R_ref``, ``v_ref``,
   0), clipped to the tension limits. The coupling of force and moment through ``A`` is what
   lets the four tensions damp all six degrees of freedom (the crane's anti-sway: the swing
   is damped by moving the centre of mass); the LQR weighs position error against swing.

4. **Integral action** (LQI): the Riccati problem is posed on the 15 states above plus the
   integral of the position error ``z_{k+1} = z_k + dt e_k`` (weight ``q_int``), so a constant
   force the model lacks (a mass error, pulleys that move a cable's exit by up to a pulley
   radius) is taken out with the loop's own poles, not by an acceleration added outside it
   (which, fast enough to matter, destabilised the loop). ``z`` is bounded by ``i_limit`` and
   held while a tension is at its limit (anti-windup) or the error is beyond ``max_error``.
5. **Large errors** (a waypoint 10 cm away): the position error is bounded at ``max_error``
   before the gain sees it, so the box approaches at the speed the loop settles to at that
   error instead of being thrown there by saturated tensions (which turns it over).

Needs ``state.orientation`` and ``state.angular_velocity`` (the MuJoCo plant measures them);
without them it is an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.model.box_statics import exp_so3, log_so3, procrustes, rot_of_quat, wrench_matrix
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.model.tension_qp import feasible_interval, tension_line

CABLE_PATHS = ("lines", "mujoco")
"""How the controller's model runs a cable: a straight line from the exit point (``lines``)
or the path of the MuJoCo model built from the same robot description (``mujoco``: over the
pulleys as MuJoCo wraps them, from its tendon Jacobian; the default where the robot has
pulleys: a cable leaves its pulley at the tangent point, up to ``pulley_radius`` from the exit
point, which straight lines do not see)."""


class MujocoPaths:
    """The wrench matrix from the tendon Jacobian of :func:`build_model` of the robot: the
    cable directions at the attachments as the MuJoCo model runs the cables (pulleys)."""

    def __init__(self, robot: RobotDescription) -> None:
        import mujoco

        from cdpr_ros.model.mujoco_model import build_model

        self._mj = mujoco
        # the cables' paths only: pulleys as in the robot, no drums (dense tendon Jacobian)
        data = robot.to_dict()
        data["transmission"] = {"pulleys": robot.mechanics.transmission.pulleys}
        self.cable = build_model(RobotDescription.from_dict(data))
        self.data = mujoco.MjData(self.cable.model)

    def wrench_matrix(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        mj, c, data = self._mj, self.cable, self.data
        data.qpos[c.qpos:c.qpos + 3] = position
        quat = np.zeros(4)
        mj.mju_mat2Quat(quat, np.ascontiguousarray(rotation).ravel())
        data.qpos[c.qpos + 3:c.qpos + 7] = quat
        mj.mj_kinematics(c.model, data)
        mj.mj_comPos(c.model, data)
        mj.mj_tendon(c.model, data)
        jac = np.array(data.ten_J).reshape(c.model.ntendon, c.model.nv)[c.tendons]
        lin = -jac[:, c.qvel:c.qvel + 3]  # dL/dp = -u
        ang = -jac[:, c.qvel + 3:c.qvel + 6] @ rotation.T  # body-frame rates to world
        return np.vstack([lin.T, ang.T])


@dataclass
class BoxGains:
    """LQR weights on the error: position (1/m^2), rotation (1/rad^2), velocity, angular
    rate; ``r`` on the tension (1/N^2); ``q_int`` on the integral of the position error
    (1/(m s)^2; 0: no integral action), whose norm is bounded at ``i_limit`` (m s);
    ``max_error`` (m) bounds the position error the loop sees (a waypoint far away is
    approached as if it were this far, so the tensions stay in range and the box upright).

    The defaults: a grid over ``q_pos`` (1e5-1e6), ``q_int`` (1e5-3e6) and ``q_vel`` (10,
    100) on the MuJoCo table's plants (c) and (d) (``cdpr-eval mujoco-table``): larger weights
    track (c) closer (circle 0.08 mm at ``q_int`` 3e6) but diverge with (d)'s 20 ms latency
    and a mass 20 % below the model; these are the largest that held in all of them."""

    q_pos: float = 1e5
    q_rot: float = 10.0
    q_vel: float = 100.0
    q_rate: float = 0.01
    r: float = 1.0
    q_int: float = 1e5
    i_limit: float = 0.05
    max_error: float = 0.02

    def __post_init__(self) -> None:
        for name in ("q_pos", "q_rot", "q_vel", "q_rate", "r", "q_int", "i_limit",
                     "max_error"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    np.isfinite(value) and value >= 0):
                raise ValueError(f"box gain {name} must be finite and >= 0, got {value!r}")
        for name in ("r", "max_error"):
            if getattr(self, name) <= 0:
                raise ValueError(f"box gain {name} must be > 0, got {getattr(self, name)}")


class BoxModelBasedController:
    """Gain-scheduled LQR of a box end effector on four cables (module docstring).

    After each :meth:`compute`: ``reference_rotation`` (the rest it steers to), ``gain``
    (4 x 12)."""

    name = "box_model_based"

    def __init__(self, robot: RobotDescription, gains: BoxGains | None = None,
                 cable_paths: str | None = None) -> None:
        if cable_paths is None:  # the MuJoCo model's paths where the cables run over pulleys
            cable_paths = "mujoco" if robot.mechanics.transmission.pulleys else "lines"
        if cable_paths not in CABLE_PATHS:
            raise ValueError(f"cable_paths must be one of {CABLE_PATHS}, got {cable_paths!r}")
        if robot.n_cables != 4:
            raise ValueError(f"box_model_based is for 4 cables, the robot has {robot.n_cables}")
        self.robot = robot
        self.gains = gains or BoxGains()
        ee = robot.mechanics.end_effector
        self.attachments = ee.attachment_points(4)
        self.inertia = np.diag(ee.principal_inertia(robot.mass))
        tr = robot.mechanics.transmission
        self.drum_mass = tr.drum_inertia / robot.drum_radius**2 if tr.has_drums else 0.0
        self.reference_rotation = np.eye(3)
        self.gain = np.zeros((4, 12))
        self.cable_paths = cable_paths
        self._paths: MujocoPaths | None = MujocoPaths(robot) if cable_paths == "mujoco" \
            else None
        self.reset()

    def wrench_matrix(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """(6, 4) forces and moments of unit tensions at a pose, by :attr:`cable_paths`."""
        if self._paths is not None:
            return self._paths.wrench_matrix(position, rotation)
        return wrench_matrix(self.robot.anchors, position, rotation, self.attachments)

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self._last_rotation: np.ndarray | None = None

    # ------------------------------------------------------------------ the model
    def _mass_matrix(self, rotation: np.ndarray, a: np.ndarray) -> np.ndarray:
        mass = np.zeros((6, 6))
        mass[:3, :3] = self.robot.mass * np.eye(3)
        mass[3:, 3:] = rotation @ self.inertia @ rotation.T
        return mass + self.drum_mass * a @ a.T

    def reference(self, position: np.ndarray, accel: np.ndarray,
                  start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(R_ref, t_ff)``: the rest of the box under the force ``m (accel - g)`` (plus the
        drums' share) at ``position`` (module docstring, step 1)."""
        robot = self.robot
        b = self.attachments
        lo, hi = robot.tension_min, robot.tension_max
        rot = np.eye(3) if start is None else start
        force = robot.mass * (accel - robot.gravity_vector)
        tensions = np.full(4, 0.5 * (lo + hi))
        for _ in range(3):
            a = self.wrench_matrix(position, rot)
            u = a[:3].T  # towards the exit points
            jac = -u
            drum = self.drum_mass * (a[:3] @ a[:3].T) @ accel
            t_p, k = tension_line(jac, force + drum)
            s_lo, s_hi = feasible_interval(t_p, k, lo, hi)
            s = float(k @ (0.5 * (lo + hi) - t_p))
            if s_lo <= s_hi:
                s = float(np.clip(s, s_lo, s_hi))
            tensions = t_p + s * k
            m = b.T @ (tensions[:, None] * u)
            if np.linalg.svd(m, compute_uv=False)[1] < 1e-9:  # one tie point: keep the yaw
                m = m + 1e-6 * max(float(np.abs(m).max()), 1.0) * rot.T
            rot = procrustes(m)
        return rot, tensions

    def linearise(self, position: np.ndarray, rotation: np.ndarray, tensions: np.ndarray,
                  dt: float, step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Discrete (ZOH, ``dt``) ``Phi`` (12 x 12) and ``Gamma`` (12 x 4) of the error
        dynamics about a rest (module docstring, step 2)."""
        def wrench(x: np.ndarray) -> np.ndarray:
            return self.wrench_matrix(position + x[:3], exp_so3(x[3:]) @ rotation) @ tensions

        stiff = np.empty((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = step
            stiff[:, j] = (wrench(e) - wrench(-e)) / (2 * step)
        a = self.wrench_matrix(position, rotation)
        m_inv = np.linalg.inv(self._mass_matrix(rotation, a))
        cont = np.zeros((16, 16))
        cont[:6, 6:12] = np.eye(6)
        cont[6:12, :6] = m_inv @ stiff
        cont[6:12, 12:] = m_inv @ a
        disc = expm(cont * dt)
        return disc[:12, :12], disc[:12, 12:]

    def _kept(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """(12, m) orthonormal basis of the error coordinates kept: all but the rotations
        (and their rates) about axes no unit tension has a moment about."""
        moments = self.wrench_matrix(position, rotation)[3:]
        u, sv, _ = np.linalg.svd(moments)
        scale = max(float(np.abs(self.attachments).max()), 1e-300)
        moved = u[:, sv > 1e-9 * max(scale, 1e-3)]
        blocks = [np.eye(3), moved, np.eye(3), moved]
        basis = np.zeros((12, 6 + 2 * moved.shape[1]))
        row, col = 0, 0
        for block in blocks:
            basis[row:row + 3, col:col + block.shape[1]] = block
            row, col = row + 3, col + block.shape[1]
        return basis

    # ------------------------------------------------------------------ the loop
    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"control period must be positive, got {dt}")
        if state.orientation is None or state.angular_velocity is None:
            raise ValueError("box_model_based needs the end effector's orientation and angular "
                             "velocity in the state (the MuJoCo plant measures them)")
        g = self.gains
        robot = self.robot
        p = np.asarray(state.position, dtype=np.float64)
        v = np.asarray(state.velocity, dtype=np.float64)
        p_ref = np.asarray(setpoint.position, dtype=np.float64)
        error = p - p_ref
        distance = float(np.linalg.norm(error))
        far = distance > g.max_error
        if far:  # approached as if max_error away (BoxGains); no integral meanwhile
            error = error * (g.max_error / distance)
        accel = np.asarray(setpoint.acceleration, dtype=np.float64)
        rot_ref, t_ff = self.reference(p_ref, accel, self._last_rotation)
        self._last_rotation = rot_ref
        self.reference_rotation = rot_ref
        phi, gam = self.linearise(p_ref, rot_ref, t_ff, dt)
        # a rotation no tension moves (about a single tie point; every rotation of a point) is
        # left out: neither controllable nor (being neutral) in need of control
        basis = self._kept(p_ref, rot_ref)
        q = basis.T @ np.diag([g.q_pos] * 3 + [g.q_rot] * 3 + [g.q_vel] * 3
                              + [g.q_rate] * 3) @ basis
        phi_r, gam_r = basis.T @ phi @ basis, basis.T @ gam
        n = phi_r.shape[0]
        n_int = 3 if g.q_int > 0 else 0
        phi_a = np.eye(n + n_int)  # the integral (step 4) appended to the kept coordinates
        phi_a[:n, :n] = phi_r
        phi_a[n:, :3] = dt * np.eye(n_int, 3)  # the kept coordinates begin with the position
        gam_a = np.vstack([gam_r, np.zeros((n_int, 4))])
        q_a = np.zeros((n + n_int, n + n_int))
        q_a[:n, :n] = q
        q_a[n:, n:] = g.q_int * np.eye(n_int)
        rr = g.r * np.eye(4)
        riccati = solve_discrete_are(phi_a, gam_a, q_a, rr)
        gain = np.linalg.solve(rr + gam_a.T @ riccati @ gam_a, gam_a.T @ riccati @ phi_a)
        self.gain = gain[:, :n] @ basis.T
        rot = rot_of_quat(np.asarray(state.orientation, dtype=np.float64))
        x = np.concatenate([error, log_so3(rot @ rot_ref.T),
                            v - np.asarray(setpoint.velocity, dtype=np.float64),
                            np.asarray(state.angular_velocity, dtype=np.float64)])
        raw = t_ff - self.gain @ x - gain[:, n:] @ self.integral[:n_int]
        tensions = np.clip(raw, robot.tension_min, robot.tension_max)
        if n_int and not far and np.array_equal(raw, tensions):  # anti-windup
            z = self.integral + dt * error
            norm = float(np.linalg.norm(z))
            self.integral = z if norm <= g.i_limit else z * (g.i_limit / norm)
        return tensions
