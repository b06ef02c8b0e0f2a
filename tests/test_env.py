"""Gymnasium env and the batched VecEnv: checkers, the paper's reward and episode rules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from cdpr_ros.model.kinematics import static_tensions, statically_feasible
from cdpr_ros.model.robot import load_robot
from cdpr_ros.rl.env import ENV_ID, CDPREnv, CDPRVecEnv
from cdpr_ros.rl.task import CDPRTask, TaskConfig
from cdpr_ros.rl.tasks import make_task

ROBOT = load_robot()


@pytest.mark.parametrize("options", [{}, {"action_type": "discrete"},
                                     {"target_velocity_obs": True}, {"mode": "paper"}])
def test_env_passes_gymnasium_and_sb3_checkers(options):
    env = gym.make(ENV_ID, **options).unwrapped
    check_env(env, skip_render_check=True)
    sb3_check_env(CDPREnv(**options), warn=True)


def test_spaces_are_the_papers():
    env = CDPREnv()
    assert env.observation_space.shape == (9,)
    np.testing.assert_allclose(env.observation_space.low[:3], [-1.004, -1.254, 0.15], atol=1e-6)
    np.testing.assert_allclose(env.observation_space.high[6:], [1.154, 1.404, 3.22], atol=1e-6)
    assert env.action_space.shape == (4,)
    assert CDPREnv(target_velocity_obs=True).observation_space.shape == (12,)
    assert list(CDPREnv(action_type="discrete").action_space.nvec) == [11] * 4


def test_action_maps_to_tension_like_the_paper():
    task = CDPRTask(ROBOT)
    np.testing.assert_allclose(task.action_to_tensions(np.array([-1, 0, 1, 0.5])),
                               [0, 7.5, 15, 11.25])
    disc = CDPRTask(ROBOT, TaskConfig(action_type="discrete"))
    np.testing.assert_allclose(disc.action_to_tensions(np.array([0, 5, 10, 3])), [0, 7.5, 15, 4.5])


def test_reward_is_the_papers_formula():
    cfg = TaskConfig(mode="paper")
    task = CDPRTask(ROBOT, cfg)
    p0, target = np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.2, 1.4])
    task.set_state(p0[None], np.zeros((1, 3)), target[None])
    t = np.array([[3.0, 4.0, 5.0, 6.0]])
    _, reward, terminated, truncated, _, _ = task.step_tensions(t)
    diag = np.linalg.norm(np.array([2.008, 2.508, 2.92]))
    d0 = np.linalg.norm(p0 - target)
    # explicit Euler from rest: position does not move on the first step
    d1 = np.linalg.norm(p0 - target)
    assert reward[0] == pytest.approx(50 * (d0 - d1) / diag + 5 * (1 - d1 / diag) - 5)
    assert not terminated[0] and not truncated[0]


def test_success_terminates_with_bonus():
    task = CDPRTask(ROBOT)
    p0 = np.array([0.0, 0.0, 1.0])
    task.set_state(p0[None], np.zeros((1, 3)), (p0 + 0.005)[None])
    _, reward, terminated, _, reached, _ = task.step_tensions(static_tensions(ROBOT, p0[None]))
    assert terminated[0] and reached[0] and reward[0] > 9000


def test_leaving_bounds_terminates_without_moving():
    task = CDPRTask(ROBOT)
    p0 = np.array([0.0, 0.0, 0.16])
    task.set_state(p0[None], np.array([[0.0, 0.0, -1.0]]), np.array([[0.0, 0.0, 1.0]]))
    _, reward, terminated, _, reached, out = task.step_tensions(np.zeros((1, 4)))
    assert terminated[0] and out[0] and not reached[0]
    np.testing.assert_array_equal(task.plant.position[0], p0)


TRACK = TaskConfig(task="track", target_velocity_obs=True, out_of_bounds_penalty=300.0)


@pytest.mark.parametrize("config", [TaskConfig(), TRACK], ids=["reach", "track"])
def test_a_step_out_of_bounds_is_undone_tensions_included(config):
    """Both tasks put position, velocity and the applied tensions back: the tensions the plant
    (and the env's info) report are those that brought the robot where it is."""
    task = make_task(ROBOT, config, n=2, seed=0)
    task.reset()
    p0 = np.array([[0.0, 0.0, 0.16], [0.0, 0.0, 1.0]])
    v0 = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    task.set_state(p0, v0)
    held = np.array([[4.0, 5.0, 6.0, 7.0], [4.0, 5.0, 6.0, 7.0]])
    task.plant.applied[:] = held
    _, _, terminated, _, _, out = task.step_tensions(np.ones((2, 4)))
    assert out.tolist() == [True, False] and terminated[0] and not terminated[1]
    np.testing.assert_array_equal(task.plant.position[0], p0[0])
    np.testing.assert_array_equal(task.plant.velocity[0], v0[0])
    np.testing.assert_array_equal(task.plant.applied[0], held[0])
    np.testing.assert_array_equal(task.plant.applied[1], np.ones(4))  # this one moved on
    assert task.plant.position[1, 2] < 1.0

    env = CDPREnv(config=config)
    env.reset(seed=0, options={"position": p0[0], "velocity": v0[0]})
    env.task.plant.applied[:] = held[0]
    *_, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["out_of_bounds"]
    np.testing.assert_array_equal(info["tensions"], held[0])


def test_truncation_after_max_steps_plus_one():
    env = CDPREnv()
    env.reset(seed=0, options={"position": [0, 0, 1.0], "target": [0.5, 0.5, 1.0]})
    hold = (static_tensions(ROBOT, np.array([0, 0, 1.0])) / 7.5) - 1
    count, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(hold.astype(np.float32))
        count += 1
        assert not terminated
    assert count == 33  # the authors' counter is checked before it increments


def test_reachable_target_sampling_and_paper_flag():
    task = CDPRTask(ROBOT, n=2000, seed=0)
    task.reset()
    assert np.all(ROBOT.workspace.contains(task.target))
    assert np.all(statically_feasible(ROBOT, task.target))
    paper = CDPRTask(ROBOT, TaskConfig(target_sampling="paper"), n=4000, seed=0)
    paper.reset()
    outside = 1 - ROBOT.workspace.contains(paper.target).mean()
    assert 0.2 < outside < 0.4  # the paper's flaw: ~30 % of targets cannot be reached


def test_curriculum_and_initial_velocity():
    task = CDPRTask(ROBOT, TaskConfig(curriculum_radius=0.1, initial_speed=0.5), n=500, seed=1)
    task.reset()
    assert np.all(np.linalg.norm(task.plant.position - np.clip(
        task.target, ROBOT.workspace.low, ROBOT.workspace.high), axis=1) <= 0.1 + 1e-12)
    assert np.all(np.abs(task.plant.velocity) <= 0.5) and np.any(task.plant.velocity != 0)


def test_vecenv_steps_like_n_single_envs():
    n = 5
    vec = CDPRVecEnv(n, seed=3)
    obs = vec.reset()
    rng = np.random.default_rng(0)
    singles = []
    for i in range(n):
        task = CDPRTask(ROBOT)
        task.set_state(vec.task.plant.position[i:i + 1], vec.task.plant.velocity[i:i + 1],
                       vec.task.target[i:i + 1])
        singles.append(task)
    for _ in range(10):
        actions = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        obs, rewards, dones, infos = vec.step(actions)
        for i, s in enumerate(singles):
            o, r, term, trunc, _, _ = s.step_tensions(s.action_to_tensions(actions[i:i + 1]))
            if dones[i]:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o[0])
                s.set_state(vec.task.plant.position[i:i + 1], vec.task.plant.velocity[i:i + 1],
                            vec.task.target[i:i + 1])
            else:
                np.testing.assert_array_equal(obs[i], o[0])
            assert rewards[i] == pytest.approx(r[0], rel=1e-6)


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="mode"):
        TaskConfig(mode="euler")
    with pytest.raises(ValueError, match="dt"):
        TaskConfig(dt=0.0)
    with pytest.raises(ValueError, match="action_type"):
        CDPREnv(action_type="binary")


def test_precision_bonus_pays_for_entering_near_the_centre():
    p0 = np.array([0.0, 0.0, 1.0])
    rewards = []
    for offset in (0.0, 0.009):
        task = CDPRTask(ROBOT, TaskConfig(precision_bonus=0.5))
        task.set_state(p0[None], np.zeros((1, 3)), (p0 + offset)[None])
        _, reward, terminated, _, reached, _ = task.step_tensions(static_tensions(ROBOT, p0[None]))
        assert terminated[0] and reached[0]
        rewards.append(reward[0])
    d = np.linalg.norm(task.plant.position[0] - (p0 + 0.009))
    assert rewards[0] > 9990
    assert rewards[0] - rewards[1] == pytest.approx(
        10000 * 0.5 * (d / (np.sqrt(3) * 0.01)), rel=0.01)
