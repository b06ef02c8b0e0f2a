"""Per-episode mass randomisation (``TaskConfig.mass_range``) and the plant's per-robot mass."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.model.dynamics import Plant, Realism
from cdpr_ros.model.robot import load_robot
from cdpr_ros.rl.task import TaskConfig
from cdpr_ros.rl.tasks import make_task

ROBOT = load_robot()
START = np.array([0.1, -0.2, 1.0])
TENSIONS = np.array([2.0, 5.0, 3.0, 4.0])


def rollout(plant: Plant, steps: int = 20) -> np.ndarray:
    plant.reset(START)
    for _ in range(steps):
        plant.step(np.tile(TENSIONS, (plant.n, 1)), 0.1)
    return plant.position.copy()


@pytest.mark.parametrize("mode", ["fine", "paper", "paper_exact"])
def test_each_robot_moves_with_its_own_mass(mode):
    scaled = Plant(ROBOT, 2, mode)
    scaled.scale_mass(np.array([1.0, 1.2]))
    together = rollout(scaled)
    nominal = rollout(Plant(ROBOT, 1, mode))[0]
    heavy = rollout(Plant(ROBOT, 1, mode, realism=Realism(mass_error=0.2)))[0]
    np.testing.assert_allclose(together[0], nominal, rtol=0, atol=1e-12)
    np.testing.assert_allclose(together[1], heavy, rtol=0, atol=1e-12)
    assert np.linalg.norm(together[1] - together[0]) > 1e-3


def test_scale_factors_must_be_positive():
    with pytest.raises(ValueError, match="mass scale factors must be > 0"):
        Plant(ROBOT, 2).scale_mass(np.array([1.0, 0.0]))


def test_each_episode_draws_its_mass_and_only_reset_ones_redraw():
    task = make_task(ROBOT, TaskConfig(mass_range=0.2), n=64, seed=3)
    task.reset()
    scale = task.plant.mass_scale
    assert scale is not None and scale.shape == (64, 1)
    assert np.all((scale >= 0.8) & (scale <= 1.2)) and np.ptp(scale) > 0.2
    before = scale.copy()
    mask = np.zeros(64, dtype=bool)
    mask[:5] = True
    task.reset(mask)
    assert np.all(task.plant.mass_scale[5:] == before[5:])
    assert np.all(task.plant.mass_scale[:5] != before[:5])


def test_without_it_nothing_is_drawn_and_episodes_are_the_same():
    plain = make_task(ROBOT, TaskConfig(), n=8, seed=3)
    randomised = make_task(ROBOT, TaskConfig(mass_range=0.2), n=8, seed=3)
    np.testing.assert_array_equal(plain.reset(), randomised.reset())  # drawn after episodes
    assert plain.plant.mass_scale is None


@pytest.mark.parametrize("value", [-0.1, 0.9, 1.5])
def test_a_mass_range_out_of_bounds_is_refused(value):
    with pytest.raises(ValueError, match=r"mass_range must be in \[0, 0.9\)"):
        TaskConfig(mass_range=value)
