"""The MuJoCo plant: N robots of one :class:`~cdpr_ros.model.mujoco_model.CableModel`.

The same interface as :class:`cdpr_ros.model.dynamics.Plant` (``step(tensions, dt)`` holds
the tensions for ``dt``, ``position``/``velocity`` (N, 3), ``applied``, ``reset``, ``observe``,
``clip``, realism, per-robot mass), so the simulator, the env and the evaluation take either;
and what only this plant has: the end effector's orientation (``orientation``, (N, 4) w x y z,
body to world) and angular velocity (``angular_velocity``, (N, 3), world frame), each cable's
length from exit point to attachment (``cable_lengths``) and its real tension at the end
effector (``cable_tensions``: the command's, less what a drum's inertia and friction take,
through the elastic cable; 0 when slack).

``position`` and ``velocity`` are the state: what is written into them (the simulator's brake)
is where the next step starts. A step of ``dt`` is ``ceil(dt / physics_dt)`` equal MuJoCo steps.

The N > 1 robots of a step run in C, in ``mujoco.rollout`` on a pool of one thread per core
(``stepper = "rollout"``), wherever that is the loop over robots and MuJoCo steps
(``stepper = "loop"``) bit for bit: when the plant sets nothing between MuJoCo steps (no cable
damping, whose force it sets before each) and the model has no constraints (whose solver
starts from a warm start that a rollout does not hand back). Elsewhere, and for one robot
(nothing to run in parallel; a simulator steps one MuJoCo step at a time), the loop runs.
:meth:`MujocoPlant.save_state` / :meth:`MujocoPlant.restore_state` put robots back exactly
where they were (an env's step undone at the bounds).
"""

from __future__ import annotations

import copy
import os
from typing import Literal

import mujoco
import numpy as np
from mujoco import rollout

from cdpr_ros.model.dynamics import Realism, check_plant_size, checked_tensions, sub_steps
from cdpr_ros.model.mujoco_model import CableModel, build_model
from cdpr_ros.model.robot import RobotDescription

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
PHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS.value  # what a rollout starts from and returns
INPUTS = mujoco.mjtState.mjSTATE_USER.value  # what it holds during a step (ctrl, applied forces)
EXACT = mujoco.mjtState.mjSTATE_INTEGRATION.value  # all that the next step depends on
Stepper = Literal["rollout", "loop"]


def constraint_free(model: mujoco.MjModel) -> bool:
    """Whether no constraint can ever be active in ``model`` (no contacts, equalities, limits,
    friction loss or flexes): then a step does not depend on the solver's warm start."""
    disabled = model.opt.disableflags
    if disabled & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT:
        return True
    contacts = not disabled & mujoco.mjtDisableBit.mjDSBL_CONTACT and (
        model.npair > 0 or (np.any(model.geom_contype) and np.any(model.geom_conaffinity)))
    return not (contacts or model.neq or model.nflex or np.any(model.jnt_limited)
                or np.any(model.tendon_limited) or np.any(model.dof_frictionloss)
                or np.any(model.tendon_frictionloss))


def tilt_of(quaternion: np.ndarray) -> np.ndarray:
    """Angle (rad) between the body's z axis and the world's, for quaternions (..., 4)."""
    q = np.asarray(quaternion, dtype=np.float64)
    x, y = q[..., 1], q[..., 2]
    norm2 = np.sum(q * q, axis=-1)
    zz = 1.0 - 2.0 * (x * x + y * y) / norm2  # R[2, 2]
    return np.arccos(np.clip(zz, -1.0, 1.0))


def tendon_arms(model: mujoco.MjModel, data: mujoco.MjData, tendons: np.ndarray,
                dofs: np.ndarray) -> np.ndarray:
    """d(length of ``tendons[j]``)/d(``dofs[j]``) after ``mj_tendon`` (its sparse Jacobian)."""
    jac = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(jac, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr,
                            model.ten_J_colind)
    return jac[tendons, dofs]


class MujocoPlant:
    """N MuJoCo robots stepped under zero-order-hold tensions."""

    mode = "mujoco"

    def __init__(self, robot: RobotDescription, n: int = 1, physics_dt: float = 1e-3,
                 realism: Realism | None = None, seed: int | None = None,
                 cable_model: CableModel | None = None) -> None:
        check_plant_size(n, physics_dt)
        self.robot = robot
        self.n = n
        self.physics_dt = physics_dt
        self.realism = realism or Realism()
        self.rng = np.random.default_rng(seed)
        self.cable = cable_model if cable_model is not None else build_model(robot, physics_dt)
        if self.cable.n_cables != robot.n_cables:
            raise ValueError(f"the MuJoCo model has {self.cable.n_cables} cables, the robot "
                             f"description {robot.n_cables}")
        base = self.cable.model
        self._nominal_mass = float(base.body_mass[self.cable.body])
        self._nominal_inertia = np.array(base.body_inertia[self.cable.body])
        self.models = [base] * n  # one shared model until a robot's mass differs
        if self.realism.mass_error:
            own = copy.deepcopy(base)
            self._set_mass(own, 1.0 + self.realism.mass_error)
            self.models = [own] * n
        self.data = [mujoco.MjData(m) for m in self.models]
        self.mass_scale: np.ndarray | None = None
        k = robot.n_cables
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self.orientation = np.tile(IDENTITY, (n, 1))
        self.angular_velocity = np.zeros((n, 3))
        self.cable_lengths = np.zeros((n, k))
        self.cable_tensions = np.zeros((n, k))
        self.applied = np.zeros((n, k))
        self._queue: list[np.ndarray] = []
        # how a step runs N > 1 robots (module docstring); "loop" may be set for any model
        self.stepper: Stepper = ("rollout" if self.cable.dampers is None
                                 and constraint_free(base) else "loop")
        self._pool: rollout.Rollout | None = None
        self._scratch: list[mujoco.MjData] = []
        self.reset(np.tile((robot.workspace.low + robot.workspace.high) / 2, (n, 1)))

    # ------------------------------------------------------------------------- mass
    @property
    def true_mass(self) -> float:
        return self.robot.mass * (1.0 + self.realism.mass_error)

    def _set_mass(self, model: mujoco.MjModel, factor: float) -> None:
        model.body_mass[self.cable.body] = self._nominal_mass * factor
        model.body_inertia[self.cable.body] = self._nominal_inertia * factor
        # and what MuJoCo derived from them at compile time: without this a step keeps the
        # compiled mass matrix of a simple body (dof_M0) and only gravity sees the new mass
        mujoco.mj_setConst(model, mujoco.MjData(model))

    def scale_mass(self, scale: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Multiply the true mass (and inertia) of every robot, or of those where ``mask`` is
        true, by ``scale`` (one factor per robot set, > 0) from now on."""
        factors = np.asarray(scale, dtype=np.float64).reshape(-1)
        if not np.all(factors > 0):
            raise ValueError(f"mass scale factors must be > 0, got {factors}")
        if self.mass_scale is None:
            self.mass_scale = np.ones((self.n, 1))
        idx = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        factors = np.broadcast_to(factors, idx.shape)
        for i, factor in zip(idx, factors, strict=True):
            if self.models[i] is self.cable.model or self.models.count(self.models[i]) > 1:
                self.models[i] = copy.deepcopy(self.cable.model)
            self._set_mass(self.models[i], (1.0 + self.realism.mass_error) * factor)
            self.mass_scale[i] = factor

    # ------------------------------------------------------------------------ state
    def reset(self, position: np.ndarray, velocity: np.ndarray | None = None,
              mask: np.ndarray | None = None, keep_jacobian: bool = False,
              orientation: np.ndarray | None = None) -> None:
        """Put robots (all, or where ``mask`` is true) at ``position``/``velocity`` with
        ``orientation`` (default upright), at rest otherwise, each cable just taut.
        ``keep_jacobian`` is the point-mass plants' (paper_exact) and has no effect here."""
        del keep_jacobian
        position = np.broadcast_to(np.asarray(position, dtype=np.float64), (self.n, 3))
        velocity = np.zeros((self.n, 3)) if velocity is None else np.broadcast_to(
            np.asarray(velocity, dtype=np.float64), (self.n, 3))
        quat = np.broadcast_to(IDENTITY if orientation is None else np.asarray(
            orientation, dtype=np.float64), (self.n, 4))
        idx = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        c = self.cable
        for i in idx:
            model, data = self.models[i], self.data[i]
            mujoco.mj_resetData(model, data)
            data.qpos[c.qpos:c.qpos + 3] = position[i]
            data.qpos[c.qpos + 3:c.qpos + 7] = quat[i] / np.linalg.norm(quat[i])
            data.qvel[c.qvel:c.qvel + 3] = velocity[i]
            if c.drum_qpos is not None and c.drum_qvel is not None \
                    and c.free_length is not None:
                for _ in range(2):  # wind each drum until its cable is at its free length
                    mujoco.mj_kinematics(model, data)
                    mujoco.mj_comPos(model, data)
                    mujoco.mj_tendon(model, data)
                    # a drum's slide moves its cable's length by its moment arm (+1 in the
                    # model built here; a user's slide joint may point either way)
                    data.qpos[c.drum_qpos] += (c.free_length - data.ten_length[c.tendons]) \
                        / tendon_arms(model, data, c.tendons, c.drum_qvel)
            mujoco.mj_forward(model, data)
            self._read(int(i))
        self.applied[idx] = 0.0
        if mask is None:
            self._queue.clear()
        else:
            for cmd in self._queue:
                cmd[idx] = 0.0

    def _read(self, i: int) -> None:
        c, data = self.cable, self.data[i]
        self.position[i] = data.qpos[c.qpos:c.qpos + 3]
        self.velocity[i] = data.qvel[c.qvel:c.qvel + 3]
        self.orientation[i] = data.qpos[c.qpos + 3:c.qpos + 7]
        rot = data.xmat[c.body].reshape(3, 3)
        self.angular_velocity[i] = rot @ data.qvel[c.qvel + 3:c.qvel + 6]
        attach = data.site_xpos[c.attach_sites]
        self.cable_lengths[i] = np.linalg.norm(attach - c.exit_points, axis=1)
        self.cable_tensions[i] = self._tensions(i)

    def _tensions(self, i: int) -> np.ndarray:
        """Each cable's tension at the end effector now (N, >= 0)."""
        c, model, data = self.cable, self.models[i], self.data[i]
        if c.free_length is None:  # ideal transmission: the actuator's force is the tension
            return np.maximum(-data.actuator_force[c.actuators] *
                              model.actuator_gear[c.actuators, 0], 0.0)
        stretch = data.ten_length[c.tendons] - c.free_length
        taut = stretch > 0
        spring = model.tendon_stiffness[c.tendons] * stretch
        damping = c.cable_damping * data.ten_velocity[c.tendons]
        return np.where(taut, np.maximum(spring + damping, 0.0), 0.0)

    def _sync(self, i: int) -> None:
        """Write ``position``/``velocity`` (which a caller may have set) into the sim."""
        c, data = self.cable, self.data[i]
        data.qpos[c.qpos:c.qpos + 3] = self.position[i]
        data.qvel[c.qvel:c.qvel + 3] = self.velocity[i]

    def hold(self) -> None:
        """Stop every robot where it is (brakes on): no linear, angular or drum motion."""
        self.velocity[:] = 0.0
        self.angular_velocity[:] = 0.0
        for data in self.data:
            data.qvel[:] = 0.0

    # ---------------------------------------------------------------------- stepping
    def clip(self, tensions: np.ndarray) -> np.ndarray:
        return np.clip(tensions, self.robot.tension_min, self.robot.tension_max)

    def step(self, tensions: np.ndarray, dt: float) -> None:
        """Hold ``tensions`` (N, n) for ``dt`` seconds (clipped to the limits at the plant)."""
        tensions = checked_tensions(tensions, self.n, self.robot.n_cables)
        applied = self.clip(self.realism.command(tensions, self._queue, self.rng))
        n_sub = sub_steps(dt, self.physics_dt)
        h = dt / n_sub
        c = self.cable
        for model in {id(m): m for m in self.models}.values():
            model.opt.timestep = h
        for i in range(self.n):
            self._sync(i)
            self.data[i].ctrl[c.actuators] = applied[i] / c.tension_per_ctrl
        if self.stepper == "rollout" and self.n > 1:
            self._rollout(n_sub)
        else:
            for i in range(self.n):
                model, data = self.models[i], self.data[i]
                for _ in range(n_sub):
                    if c.dampers is not None:
                        self._apply_damping(i)
                    mujoco.mj_step(model, data)
        for i in range(self.n):
            mujoco.mj_forward(self.models[i], self.data[i])  # derived quantities at the end
            self._read(i)
        self.applied = applied

    def _rollout(self, n_sub: int) -> None:
        """``n_sub`` MuJoCo steps of every robot under its ``ctrl`` in ``mujoco.rollout``."""
        if self._pool is None:
            threads = min(self.n, len(os.sched_getaffinity(0)))
            self._pool = rollout.Rollout(nthread=threads)
            self._scratch = [mujoco.MjData(self.cable.model) for _ in range(threads)]
        base, n = self.cable.model, self.n
        start = np.empty((n, mujoco.mj_stateSize(base, PHYSICS)))
        warm = np.empty((n, base.nv))
        inputs = np.empty((n, mujoco.mj_stateSize(base, INPUTS)))
        for i, (model, data) in enumerate(zip(self.models, self.data, strict=True)):
            mujoco.mj_getState(model, data, start[i], PHYSICS)
            mujoco.mj_getState(model, data, inputs[i], INPUTS)
            warm[i] = data.qacc_warmstart
        states = np.empty((n, n_sub, start.shape[1]))
        # every array of the shape rollout checks for (skipping its checks: ~80 us a call)
        self._pool.rollout(self.models, self._scratch, start,
                           np.ascontiguousarray(np.repeat(inputs[:, None], n_sub, axis=1)),
                           control_spec=INPUTS, nstep=n_sub, initial_warmstart=warm,
                           state=states, sensordata=np.empty((n, n_sub, base.nsensordata)),
                           skip_checks=True)
        for i, (model, data) in enumerate(zip(self.models, self.data, strict=True)):
            mujoco.mj_setState(model, data, states[i, -1], PHYSICS)

    def save_state(self) -> np.ndarray:
        """Everything the next step of each robot depends on, (N, size) (with ``applied``)."""
        size = mujoco.mj_stateSize(self.cable.model, EXACT)
        saved = np.empty((self.n, size + self.robot.n_cables))
        for i, (model, data) in enumerate(zip(self.models, self.data, strict=True)):
            self._sync(i)
            mujoco.mj_getState(model, data, saved[i, :size], EXACT)
        saved[:, size:] = self.applied
        return saved

    def restore_state(self, saved: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Put robots (all, or where ``mask`` is true) back as :meth:`save_state` found them
        (the mass, the delay queue and the random streams are not part of it)."""
        size = mujoco.mj_stateSize(self.cable.model, EXACT)
        if np.shape(saved) != (self.n, size + self.robot.n_cables):
            raise ValueError(f"expected a saved state of shape "
                             f"{(self.n, size + self.robot.n_cables)}, got {np.shape(saved)}")
        idx = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        for i in idx:
            model, data = self.models[i], self.data[i]
            mujoco.mj_setState(model, data, saved[i, :size], EXACT)
            mujoco.mj_forward(model, data)
            self._read(int(i))
            self.applied[i] = saved[i, size:]

    def _apply_damping(self, i: int) -> None:
        """Cable damping while taut, never more than the spring's pull (a cable never pushes),
        from the cables' lengths and speeds now (after a step, MuJoCo's are the step's start)."""
        c, model, data = self.cable, self.models[i], self.data[i]
        assert c.free_length is not None and c.dampers is not None
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fwdVelocity(model, data)
        stretch = data.ten_length[c.tendons] - c.free_length
        spring = model.tendon_stiffness[c.tendons] * stretch
        damping = c.cable_damping * data.ten_velocity[c.tendons]
        data.ctrl[c.dampers] = np.where(stretch > 0, np.maximum(damping, -spring), 0.0)

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured position and velocity (with sensor noise when enabled)."""
        return self.realism.measure(self.position, self.velocity, self.rng)

    @property
    def tilt(self) -> np.ndarray:
        """(N,) angle between the end effector's z axis and the vertical, rad."""
        return tilt_of(self.orientation)
