"""The tracking task: random references, observation, reward and episode rules."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.model.robot import load_robot
from cdpr_ros.rl.env import CDPREnv, CDPRVecEnv, MultiRateVecEnv
from cdpr_ros.rl.task import TaskConfig
from cdpr_ros.rl.tracking_task import RandomReferences, TrackingTask

ROBOT = load_robot()
TRACK = TaskConfig(task="track", target_velocity_obs=True, target_error_gain=10.0,
                   max_steps=50, out_of_bounds_penalty=300.0)


def test_env_passes_gymnasium_checker():
    env = CDPREnv(config=TRACK)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (12,)


def test_references_stay_inside_and_below_their_speed():
    refs = RandomReferences(ROBOT, 2000, max_speed=0.6)
    refs.draw(np.random.default_rng(0), np.arange(2000))
    h = 1e-5
    for t in np.linspace(0.0, 30.0, 31):
        p, v = refs.sample(np.full(2000, t))
        assert np.all(ROBOT.workspace.contains(p))
        assert np.all(np.linalg.norm(v, axis=1) <= 0.6 + 1e-9)
        p2, _ = refs.sample(np.full(2000, t + h))
        np.testing.assert_allclose((p2 - p) / h, v, atol=1e-4)
    flat = np.all(refs.amp == 0.0, axis=(1, 2))
    jumps = np.any(refs.jump != 0.0, axis=1)
    assert 0.07 < (flat & ~jumps).mean() < 0.13  # one episode in ten holds still
    assert 0.17 < jumps.mean() < 0.23 and np.all(flat[jumps])  # one in five jumps
    assert np.all(np.linalg.norm(refs.jump, axis=1) <= 0.4 + 1e-9)
    p0, _ = refs.sample(refs.jump_time - 1e-6)
    p1, _ = refs.sample(refs.jump_time)
    np.testing.assert_allclose(p1 - p0, refs.jump, atol=1e-5)  # the sinusoids move 1e-6 s


def test_observation_reward_and_truncation():
    task = TrackingTask(ROBOT, TRACK, n=3, seed=1)
    obs = task.reset()
    p = task.plant.position
    np.testing.assert_allclose(obs[:, 6:9], 10.0 * (task.target - p), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(obs[:, 9:], task.target_velocity, rtol=1e-5, atol=1e-6)
    hold = np.full((3, 4), 5.0)
    steps = 0
    while True:
        obs, reward, terminated, truncated, reached, out = task.step_tensions(hold)
        steps += 1
        assert not reached.any()
        ref_p, _ = task.references.sample(task.time)
        error = np.linalg.norm(task.plant.position - ref_p, axis=1)
        want = -np.log1p(error / TRACK.track_error_scale) - np.where(out, 300.0, 0.0)
        np.testing.assert_allclose(reward[~out], want[~out], rtol=1e-9)
        if (terminated | truncated).all() or steps >= 50:
            break
    assert steps == 50 and (truncated | terminated).all()


def test_pid_with_feedforward_tracks_the_references():
    """The references are trackable under the 0-15 N limits: a tuned PID follows them."""
    env = CDPRVecEnv(1, config=TRACK, seed=4)
    gains = load_gains(None, 0.1)
    errors = []
    for _ in range(8):
        env.reset()
        pid = PIDController(ROBOT, gains)
        for _ in range(TRACK.max_steps):
            t = env.task
            p, v = t.plant.observe()
            tensions = pid.compute(State(p[0], v[0]),
                                   Setpoint(t.target[0], t.target_velocity[0]), 0.1)
            _, reward, done, _ = env.step((tensions[None] / 7.5 - 1.0).astype(np.float32))
            if done[0]:
                break
            errors.append(np.linalg.norm(t.plant.position[0] - t.target[0]))
    assert np.median(errors) < 0.01  # no acceleration feed-forward here


def test_bad_tracking_options_are_rejected():
    with pytest.raises(ValueError, match="target_velocity_obs"):
        TaskConfig(task="track")
    with pytest.raises(ValueError, match="task must be"):
        TaskConfig(task="hover")
    with pytest.raises(ValueError, match="target_error_gain"):
        TaskConfig(target_error_gain=0.0)
    with pytest.raises(ValueError, match="precision_bonus"):
        TaskConfig(precision_bonus=1.0)


def test_multirate_vecenv_runs_each_group_at_its_period():
    dts = [0.05, 0.1, 0.3]
    env = MultiRateVecEnv(7, dts, ROBOT, TRACK, seed=2)
    obs = env.reset()
    assert obs.shape == (7, 13) and env.observation_space.shape == (13,)
    np.testing.assert_allclose(obs[:, -1], [0.05, 0.05, 0.05, 0.1, 0.1, 0.3, 0.3], rtol=1e-6)
    assert [t.config.max_steps for t in env.tasks] == [100, 50, 17]  # 5 s at every rate
    env.step(np.zeros((7, 4), dtype=np.float32))
    np.testing.assert_allclose([t.time[0] for t in env.tasks], dts)
    with pytest.raises(ValueError, match="one env per rate"):
        MultiRateVecEnv(2, dts, ROBOT, TRACK)


def test_latency_holds_the_previous_command_first():
    cfg = TRACK.with_options(max_latency=0.05)
    a, b = TrackingTask(ROBOT, cfg, n=1, seed=5), TrackingTask(ROBOT, TRACK, n=1, seed=5)
    a.reset()
    b.reset()
    hold = np.full((1, 4), 6.0)
    for task in (a, b):
        task.plant.applied[:] = hold  # the command before: same as the new one
        task.step_tensions(hold)
    np.testing.assert_allclose(a.plant.position, b.plant.position, atol=1e-12)
    a.step_tensions(np.full((1, 4), 9.0))
    b.step_tensions(np.full((1, 4), 9.0))
    assert np.linalg.norm(a.plant.position - b.plant.position) > 1e-5  # 6 N held a while longer
    with pytest.raises(ValueError, match="max_latency"):
        TRACK.with_options(max_latency=0.1)
    rates = MultiRateVecEnv(4, [0.02, 0.1], ROBOT, cfg)
    assert [t.config.max_latency for t in rates.tasks] == [0.01, 0.05]
