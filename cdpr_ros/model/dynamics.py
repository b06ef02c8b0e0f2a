"""Point-mass CDPR dynamics under zero-order-hold cable tensions, batched over robots.

Two integration modes for a running robot (:data:`INTEGRATION_MODES`, the simulator's):

* ``paper``: the authors' env, step-exact: explicit Euler at the control period,
  ``a = -J^T t / m + g``, ``p' = p + dt v``, ``v' = clip(v + dt a, -v_max, v_max)``.
* ``fine`` (default): velocity Verlet sub-steps of ``physics_dt`` (1 ms), no velocity clip.
  The cable force depends on position only, so velocity Verlet is second order, symplectic
  and exact whenever the acceleration is constant (free fall, the constant-force case); the
  tests compare it with the analytic solutions and with a tight adaptive RK45 reference.

and one more for offline evaluation (:data:`PLANT_MODES`):

* ``paper_exact``: ``paper`` with the state handling of the authors' env, so that their
  evaluation is reproduced to the last bit that matters. The Jacobian is evaluated at
  :attr:`Plant.jacobian_position`, the position the last step computed (their ``cdpr.pos``),
  which :meth:`Plant.reset` leaves where it was with ``keep_jacobian`` (their evaluation sets
  the start state without it, so the first step of a trajectory uses the Jacobian of where
  the run before ended); position and velocity are stored as float32 after every step (their
  state vector is float32), while the Jacobian position keeps the float64 value.

Every function takes arrays of shape (N, 3) (positions, velocities) and (N, n) (tensions);
one robot is the N = 1 case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_ros.model.fine_kernel import compile_for, verlet_sub_steps
from cdpr_ros.model.kinematics import cable_force, jacobian
from cdpr_ros.model.robot import RobotDescription

INTEGRATION_MODES: tuple[str, ...] = ("paper", "fine")
PLANT_MODES: tuple[str, ...] = (*INTEGRATION_MODES, "paper_exact")


def acceleration(
    robot: RobotDescription, position: np.ndarray, tensions: np.ndarray,
    mass: float | np.ndarray | None = None
) -> np.ndarray:
    """``-J^T t / m + g`` with ``J`` at ``position`` (N, 3) for ``tensions`` (N, n)."""
    m = robot.mass if mass is None else mass
    return cable_force(jacobian(robot.anchors, position), tensions) / m + robot.gravity_vector


def step_paper(
    robot: RobotDescription,
    position: np.ndarray,
    velocity: np.ndarray,
    tensions: np.ndarray,
    dt: float,
    mass: float | np.ndarray | None = None,
    jacobian_at: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One explicit-Euler step of the paper's env (velocity clipped per axis), the Jacobian
    at ``jacobian_at`` (default: ``position``)."""
    acc = acceleration(robot, position if jacobian_at is None else jacobian_at, tensions, mass)
    new_position = position + dt * velocity
    new_velocity = np.clip(velocity + dt * acc, -robot.max_speed, robot.max_speed)
    return new_position, new_velocity


def sub_steps(dt: float, physics_dt: float) -> int:
    """How many equal sub-steps no longer than ``physics_dt`` make ``dt``."""
    return max(1, int(np.ceil(dt / physics_dt - 1e-9)))


def step_fine(
    robot: RobotDescription,
    position: np.ndarray,
    velocity: np.ndarray,
    tensions: np.ndarray,
    dt: float,
    physics_dt: float = 1e-3,
    mass: float | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate ``dt`` seconds with velocity-Verlet sub-steps no longer than ``physics_dt``
    (the compiled kernel of :mod:`cdpr_ros.model.fine_kernel`)."""
    n_sub = sub_steps(dt, physics_dt)
    p = np.asarray(position, dtype=np.float64)
    m = robot.mass if mass is None else mass
    inv_m = np.broadcast_to(1.0 / np.asarray(m, dtype=np.float64).reshape(-1), p.shape[:1])
    return verlet_sub_steps(p, velocity, tensions, robot.anchors, robot.gravity_vector,
                            inv_m, n_sub, dt / n_sub)


def step_fine_numpy(
    robot: RobotDescription,
    position: np.ndarray,
    velocity: np.ndarray,
    tensions: np.ndarray,
    dt: float,
    physics_dt: float = 1e-3,
    mass: float | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`step_fine` as numpy array code: the reference the compiled kernel is tested
    equal to (bit for bit), and what it replaced."""
    n_sub = sub_steps(dt, physics_dt)
    h = dt / n_sub
    m = robot.mass if mass is None else mass
    anchors = robot.anchors
    g = robot.gravity_vector
    p = np.array(position, dtype=np.float64)
    v = np.array(velocity, dtype=np.float64)
    t = np.asarray(tensions, dtype=np.float64)[..., None]  # (N, n, 1)
    inv_m = 1.0 / m

    def acc(pos: np.ndarray) -> np.ndarray:
        vec = pos[..., None, :] - anchors
        unit = vec / np.sqrt(np.einsum("...ij,...ij->...i", vec, vec))[..., None]
        return g - inv_m * (unit * t).sum(axis=-2)

    a = acc(p)
    half_h = 0.5 * h
    for _ in range(n_sub):
        v += half_h * a
        p += h * v
        a = acc(p)
        v += half_h * a
    return p, v


def check_plant_size(n: int, physics_dt: float) -> None:
    """Refuse a batch of no robots or a physics step outside (0, 0.1] s (every plant)."""
    if not 0 < physics_dt <= 0.1:
        raise ValueError(f"physics_dt must be in (0, 0.1] s, got {physics_dt}")
    if n < 1:
        raise ValueError(f"need at least one robot, got n={n}")


def checked_tensions(tensions: np.ndarray, n: int, n_cables: int) -> np.ndarray:
    """``tensions`` as float64 of shape (n, n_cables), all finite; else a ValueError."""
    tensions = np.asarray(tensions, dtype=np.float64)
    if tensions.shape != (n, n_cables):
        raise ValueError(f"expected tensions of shape {(n, n_cables)}, got {tensions.shape}")
    if not np.all(np.isfinite(tensions)):
        raise ValueError("tensions must be finite")
    return tensions


@dataclass
class Realism:
    """Optional imperfections for robustness studies; all off by default.

    ``mass_error`` scales the plant's true mass (0.2 = 20 % heavier than the model);
    ``sensor_noise`` / ``velocity_noise`` are Gaussian std (m, m/s) added to what is observed;
    ``actuation_noise`` is Gaussian std (N) added to the commanded tensions before clipping;
    ``delay_steps`` delays each command by that many control periods.
    """

    mass_error: float = 0.0
    sensor_noise: float = 0.0
    velocity_noise: float = 0.0
    actuation_noise: float = 0.0
    delay_steps: int = 0

    def __post_init__(self) -> None:
        if not -0.9 <= self.mass_error <= 10.0:
            raise ValueError(f"mass_error must be in [-0.9, 10], got {self.mass_error}")
        for name in ("sensor_noise", "velocity_noise", "actuation_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not (isinstance(self.delay_steps, int) and 0 <= self.delay_steps <= 100):
            raise ValueError(f"delay_steps must be an integer in [0, 100], got {self.delay_steps}")

    def command(self, tensions: np.ndarray, queue: list[np.ndarray],
                rng: np.random.Generator) -> np.ndarray:
        """What reaches the plant of ``tensions`` (N, n): ``delay_steps`` periods late through
        ``queue`` (zeros until then), plus actuation noise (before the plant's clip)."""
        if self.delay_steps:
            queue.append(tensions.copy())
            tensions = queue.pop(0) if len(queue) > self.delay_steps else np.zeros_like(tensions)
        if self.actuation_noise:
            tensions = tensions + rng.normal(0.0, self.actuation_noise, tensions.shape)
        return tensions

    def measure(self, position: np.ndarray, velocity: np.ndarray,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``position`` and ``velocity`` with the sensor noise (position first)."""
        p, v = position.copy(), velocity.copy()
        if self.sensor_noise:
            p += rng.normal(0.0, self.sensor_noise, p.shape)
        if self.velocity_noise:
            v += rng.normal(0.0, self.velocity_noise, v.shape)
        return p, v

    @property
    def active(self) -> bool:
        return any(
            (self.mass_error, self.sensor_noise, self.velocity_noise, self.actuation_noise,
             self.delay_steps)
        )


class Plant:
    """N simulated robots: state, zero-order-hold stepping, clipping, optional realism."""

    def __init__(
        self,
        robot: RobotDescription,
        n: int = 1,
        mode: str = "fine",
        physics_dt: float = 1e-3,
        realism: Realism | None = None,
        seed: int | None = None,
    ) -> None:
        if mode not in PLANT_MODES:
            raise ValueError(f"integration mode must be one of {PLANT_MODES}, got {mode!r}")
        check_plant_size(n, physics_dt)
        self.robot = robot
        self.n = n
        self.mode = mode
        if mode == "fine":  # the first step must not be the one that waits for the compiler
            compile_for(n, robot.n_cables)
        self.physics_dt = physics_dt
        self.realism = realism or Realism()
        self.rng = np.random.default_rng(seed)
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        # where the next step evaluates the Jacobian (paper_exact; NaN: nowhere yet)
        self.jacobian_position = np.full((n, 3), np.nan)
        self.applied = np.zeros((n, robot.n_cables))
        self._queue: list[np.ndarray] = []
        # per-robot factor on the true mass (domain randomisation); None: 1 for every robot
        self.mass_scale: np.ndarray | None = None

    @property
    def true_mass(self) -> float:
        return self.robot.mass * (1.0 + self.realism.mass_error)

    def scale_mass(self, scale: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Multiply the true mass of every robot, or of those where ``mask`` is true, by
        ``scale`` (one factor per robot set, > 0) from now on."""
        if self.mass_scale is None:
            self.mass_scale = np.ones((self.n, 1))
        idx = slice(None) if mask is None else mask
        factors = np.asarray(scale, dtype=np.float64).reshape(-1, 1)
        if not np.all(factors > 0):
            raise ValueError(f"mass scale factors must be > 0, got {factors.ravel()}")
        self.mass_scale[idx] = factors

    def reset(self, position: np.ndarray, velocity: np.ndarray | None = None,
              mask: np.ndarray | None = None, keep_jacobian: bool = False) -> None:
        """Set the state of all robots, or of those where ``mask`` is true. With
        ``keep_jacobian`` the Jacobian position stays where the last step left it (paper_exact:
        the first step then uses that Jacobian), except where no step has set it yet."""
        position = np.broadcast_to(np.asarray(position, dtype=np.float64), (self.n, 3))
        velocity = np.zeros((self.n, 3)) if velocity is None else np.broadcast_to(
            np.asarray(velocity, dtype=np.float64), (self.n, 3))
        idx = slice(None) if mask is None else mask
        self.position[idx] = position[idx]
        self.velocity[idx] = velocity[idx]
        move = np.ones(self.n, dtype=bool) if mask is None else np.array(mask, dtype=bool)
        if keep_jacobian:
            move &= np.isnan(self.jacobian_position).any(axis=1)
        self.jacobian_position[move] = position[move]
        self.applied[idx] = 0.0
        if mask is None:
            self._queue.clear()
        else:
            for cmd in self._queue:
                cmd[idx] = 0.0

    def clip(self, tensions: np.ndarray) -> np.ndarray:
        return np.clip(tensions, self.robot.tension_min, self.robot.tension_max)

    def step(self, tensions: np.ndarray, dt: float) -> None:
        """Hold ``tensions`` (N, n) for ``dt`` seconds (clipped to the limits at the plant)."""
        tensions = checked_tensions(tensions, self.n, self.robot.n_cables)
        applied = self.clip(self.realism.command(tensions, self._queue, self.rng))
        mass: float | np.ndarray = self.true_mass
        if self.mass_scale is not None:
            mass = mass * self.mass_scale  # (n, 1): each robot's own
        if self.mode == "paper_exact":
            at = np.where(np.isnan(self.jacobian_position), self.position,
                          self.jacobian_position)
            position, velocity = step_paper(self.robot, self.position, self.velocity, applied,
                                            dt, mass, jacobian_at=at)
            self.jacobian_position = position
            self.position = position.astype(np.float32).astype(np.float64)
            self.velocity = velocity.astype(np.float32).astype(np.float64)
        else:
            if self.mode == "paper":
                self.position, self.velocity = step_paper(
                    self.robot, self.position, self.velocity, applied, dt, mass)
            else:
                self.position, self.velocity = step_fine(
                    self.robot, self.position, self.velocity, applied, dt, self.physics_dt,
                    mass)
            self.jacobian_position = self.position.copy()
        self.applied = applied

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured position and velocity (with sensor noise when enabled)."""
        return self.realism.measure(self.position, self.velocity, self.rng)
