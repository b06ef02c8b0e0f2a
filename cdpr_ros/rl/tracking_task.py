"""Tracking task: follow a reference that moves in time (``TaskConfig(task="track")``).

The paper's task is reaching fixed targets; a robot following a trajectory at a fixed
control rate needs a policy trained on moving references. Each episode draws a smooth random
reference per robot, a sum of three sinusoids per axis around a statically feasible centre,
kept inside the position bounds by construction and below a random peak speed of at most
``track_max_speed``; one episode in ten holds still, and one in five holds a point and then
jumps to another (up to ``JUMP_M`` away) at a random time, as waypoints do. The robot starts
near the reference, moving with it. The observation carries the reference position and
velocity at the current control instant (12-D); the reward is
``-ln(1 + e / track_error_scale)`` with ``e`` the distance to the reference at the next
instant, which is what timed tracking scores
(:func:`cdpr_ros.evaluation.protocols.run_timed`). With ``max_latency`` each new command
starts a random fraction of the period late (the previous one holds until then). Leaving the
bounds terminates the episode with ``out_of_bounds_penalty`` and undoes the step, as in the
reaching task; episodes are truncated after ``max_steps`` steps.
"""

from __future__ import annotations

import numpy as np

from cdpr_ros.model.kinematics import sample_feasible
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.rl.task import CDPRTask, TaskConfig

N_TERMS = 3
HOLD_SHARE = 0.1
JUMP_SHARE = 0.2
JUMP_M = 0.4
MARGIN_M = 0.05
MAX_AMPLITUDE_M = 0.6


class RandomReferences:
    """N references ``c + sum_j a_j sin(w_j t + phi_j) + J [t >= t_J]`` (per axis), drawn anew
    per robot; ``J`` is zero except in jump episodes, whose sinusoids are zero."""

    def __init__(self, robot: RobotDescription, n: int, max_speed: float) -> None:
        self.robot = robot
        self.max_speed = max_speed
        self.centre = np.zeros((n, 3))
        self.amp = np.zeros((n, N_TERMS, 3))
        self.omega = np.ones((n, N_TERMS, 3))
        self.phase = np.zeros((n, N_TERMS, 3))
        self.jump = np.zeros((n, 3))
        self.jump_time = np.zeros(n)

    def draw(self, rng: np.random.Generator, idx: np.ndarray) -> None:
        k = len(idx)
        ws = self.robot.workspace
        centre = sample_feasible(self.robot, rng, k, MARGIN_M)
        room = np.minimum(np.minimum(centre - ws.low, ws.high - centre) - MARGIN_M,
                          MAX_AMPLITUDE_M)  # (k, 3): sum of amplitudes per axis stays inside
        share = rng.uniform(0.0, 1.0, (k, N_TERMS, 3))
        share *= rng.uniform(0.0, 1.0, (k, 1, 3)) / share.sum(axis=1, keepdims=True)
        amp = share * np.maximum(room, 0.0)[:, None, :]
        kind = rng.uniform(size=k)
        jumps = kind >= 1.0 - JUMP_SHARE
        amp[(kind < HOLD_SHARE) | jumps] = 0.0
        goal = sample_feasible(self.robot, rng, k, MARGIN_M)
        step = goal - centre
        step *= np.minimum(1.0, JUMP_M / np.maximum(np.linalg.norm(step, axis=1), 1e-12))[:, None]
        self.jump[idx] = np.where(jumps[:, None], step, 0.0)
        self.jump_time[idx] = rng.uniform(0.5, 4.0, k)
        omega = rng.uniform(0.2, 2.0, (k, N_TERMS, 3))
        peak = np.linalg.norm((amp * omega).sum(axis=1), axis=1)  # bound on the speed
        limit = rng.uniform(0.0, self.max_speed, k)
        scale = np.where(peak > limit, limit / np.maximum(peak, 1e-12), 1.0)
        self.centre[idx] = centre
        self.amp[idx] = amp
        self.omega[idx] = omega * scale[:, None, None]
        self.phase[idx] = rng.uniform(0.0, 2 * np.pi, (k, N_TERMS, 3))

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity (N, 3) of every reference at times ``t`` (N,)."""
        arg = self.omega * t[:, None, None] + self.phase
        pos = self.centre + (self.amp * np.sin(arg)).sum(axis=1)
        pos = pos + self.jump * (t >= self.jump_time)[:, None]
        vel = (self.amp * self.omega * np.cos(arg)).sum(axis=1)
        return pos, vel

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        """Acceleration (N, 3) of every reference at times ``t`` (N,); a jump has none."""
        arg = self.omega * t[:, None, None] + self.phase
        return -(self.amp * self.omega**2 * np.sin(arg)).sum(axis=1)


class TrackingTask(CDPRTask):
    """N episodes of reference tracking over one batched plant (same spaces as 12-D reaching)."""

    def __init__(self, robot: RobotDescription, config: TaskConfig | None = None, n: int = 1,
                 seed: int | None = None) -> None:
        super().__init__(robot, config, n, seed)
        self.references = RandomReferences(robot, n, self.config.track_max_speed)
        self.time = np.zeros(n)

    def _draw_episodes(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """A new reference per robot ``idx``; the robot starts near it, moving with it."""
        self.references.draw(self.rng, idx)
        self.time[idx] = 0.0
        ref_p, ref_v = self.references.sample(self.time)
        ws = self.robot.workspace
        k = len(idx)
        start = np.clip(ref_p[idx] + self.rng.normal(0.0, 0.02, (k, 3)), ws.low, ws.high)
        velocity = ref_v[idx] + self.rng.normal(0.0, 0.05, (k, 3))
        return start, velocity, ref_p[idx], ref_v[idx]

    def step_tensions(self, tensions: np.ndarray) -> tuple[np.ndarray, ...]:
        cfg = self.config
        truncated = self.steps >= cfg.max_steps - 1
        # the previous command still acts for a while (training only)
        latency = self.rng.uniform(0.0, cfg.max_latency) if cfg.max_latency else 0.0
        position, out = self._advance(tensions, latency)
        self.steps += 1
        self.time += cfg.dt
        self.target, self.target_velocity = self.references.sample(self.time)
        error = np.linalg.norm(position - self.target, axis=1)
        reward = -np.log1p(error / cfg.track_error_scale)
        reward = np.where(out, reward - cfg.out_of_bounds_penalty, reward)
        reached = np.zeros(self.n, dtype=bool)
        return self.observation(), reward, out, truncated & ~out, reached, out
