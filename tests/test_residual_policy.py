"""Residual policies on the model-based controller: the batched controller, the training task and
the one-robot controller the nodes run are the same loop."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.gains import load_table, read_table
from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
from cdpr_ros.control.model_based_batch import BatchedModelBased
from cdpr_ros.control.network import PolicyNetwork
from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.model.kinematics import sample_feasible
from cdpr_ros.model.robot import load_robot
from cdpr_ros.policy.factory import make_policy_controller
from cdpr_ros.policy.residual import ResidualPolicyController, gains_table
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.rl.env import CDPRVecEnv, MultiRateVecEnv
from cdpr_ros.rl.manifest import PolicyError
from cdpr_ros.rl.residual_task import RESIDUAL_LAYOUT
from cdpr_ros.rl.task import TaskConfig
from cdpr_ros.rl.tasks import make_task

ROBOT = load_robot()
RESIDUAL = TaskConfig(task="track", target_velocity_obs=True, base="model_based", dt_obs=True,
                      max_steps=100, mass_range=0.2, max_latency=0.03)


def network(inputs: int, seed: int = 0, scale: float = 0.3) -> PolicyNetwork:
    rng = np.random.default_rng(seed)
    layers = [(rng.normal(0, scale, (inputs, 16)).astype(np.float32), np.zeros(16, np.float32)),
              (rng.normal(0, scale, (16, 3)).astype(np.float32),
               rng.normal(0, scale, 3).astype(np.float32))]
    return PolicyNetwork(layers, ["tanh", None], "clip", low=-np.ones(3), high=np.ones(3))


@pytest.mark.parametrize("dt", [0.02, 0.1, 0.3])
def test_the_batched_controller_is_the_one_robot_controller(dt):
    gains = load_table(ModelBasedGains, None, dt)
    n = 64
    batched = BatchedModelBased(ROBOT, gains, n, dt)
    singles = [ModelBasedController(ROBOT, gains) for _ in range(n)]
    rng = np.random.default_rng(1)
    for step in range(6):  # small errors, then metres away: bounded feedback, projections
        p = sample_feasible(ROBOT, rng, n)
        v = rng.normal(0, 0.3, (n, 3))
        ref = p + rng.normal(0, 0.02 if step < 3 else 1.0, (n, 3))
        ref_v, ref_a = rng.normal(0, 0.3, (n, 3)), rng.normal(0, 1.0, (n, 3))
        extra = rng.normal(0, 1.0, (n, 3))
        got = batched.compute(p, v, ref, ref_v, ref_a, extra)
        for i, single in enumerate(singles):
            want = single.compute(State(p[i], v[i]), Setpoint(ref[i], ref_v[i], ref_a[i]), dt,
                                  extra[i])
            np.testing.assert_allclose(got[i], want, rtol=0, atol=1e-12)
            np.testing.assert_allclose(batched.commanded_accel[i], single.commanded_accel,
                                       rtol=0, atol=1e-12)
        np.testing.assert_array_equal(batched.limited, [s.limited for s in singles])
    assert batched.projections == sum(s.projections for s in singles) > 0


def test_no_extra_acceleration_leaves_the_controller_as_it_was():
    gains = load_table(ModelBasedGains, None, 0.1)
    a, b = ModelBasedController(ROBOT, gains), ModelBasedController(ROBOT, gains)
    state, setpoint = State([0.1, 0.2, 1.0], [0.1, 0, 0]), Setpoint([0.12, 0.2, 1.01])
    np.testing.assert_array_equal(a.compute(state, setpoint, 0.1),
                                  b.compute(state, setpoint, 0.1, np.zeros(3)))


def test_the_training_task_and_the_node_controller_take_the_same_steps():
    task = make_task(ROBOT, RESIDUAL, n=1, seed=3)
    net = network(RESIDUAL.obs_dim)
    controller = ResidualPolicyController(ROBOT, net, RESIDUAL, read_table(ModelBasedGains))
    obs = task.reset()
    for _ in range(60):
        state = State(task.observed_position[0], task.observed_velocity[0])
        setpoint = Setpoint(task.target[0].copy(), task.target_velocity[0].copy(),
                            task.references.acceleration(task.time)[0])
        np.testing.assert_array_equal(controller.observation(state, setpoint, RESIDUAL.dt),
                                      obs[0])
        mine = controller.compute(state, setpoint, RESIDUAL.dt)
        tensions = task.action_to_tensions(net(obs))
        np.testing.assert_allclose(mine, tensions[0], rtol=0, atol=1e-12)
        obs, _, terminated, truncated, _, _ = task.step_tensions(tensions)
        assert not (terminated[0] or truncated[0])
    assert np.any(obs[0, 15:18] != 0)  # the disturbance slot was live


def test_a_zero_policy_is_the_model_based_controller():
    zero = PolicyNetwork([(np.zeros((RESIDUAL.obs_dim, 3), np.float32), np.zeros(3, np.float32))],
                         [None], "clip", low=-np.ones(3), high=np.ones(3))
    residual = ResidualPolicyController(ROBOT, zero, RESIDUAL, read_table(ModelBasedGains))
    plain = ModelBasedController(ROBOT, load_table(ModelBasedGains, None, 0.1))
    circle = make_timed("circle", period=10.0)
    a = run_timed(residual, ROBOT, circle, 0.1, max_latency=0.02)
    b = run_timed(plain, ROBOT, circle, 0.1, max_latency=0.02)
    np.testing.assert_array_equal(a.positions, b.positions)


def test_each_period_runs_on_its_own_gains_entry():
    controller = ResidualPolicyController(ROBOT, network(RESIDUAL.obs_dim), RESIDUAL,
                                          read_table(ModelBasedGains))
    state, setpoint = State([0.0, 0.0, 1.0], [0, 0, 0]), Setpoint([0.0, 0.0, 1.0])
    controller.compute(state, setpoint, 0.019)
    assert controller.base_dt == 0.02
    assert controller.base is not None
    assert controller.base.gains == load_table(ModelBasedGains, None, 0.02)
    controller.compute(state, setpoint, 0.25)
    assert controller.base_dt == 0.2


def test_spaces_and_layout():
    env = MultiRateVecEnv(4, [0.05, 0.1], ROBOT, RESIDUAL, seed=0)
    assert env.action_space.shape == (3,)
    assert env.observation_space.shape == (22,) == (3 * len(RESIDUAL_LAYOUT) + 1,)
    obs = env.reset()
    assert obs.shape == (4, 22)
    np.testing.assert_array_equal(obs[:, 15:], np.concatenate(
        [np.zeros((4, 6)), [[0.05], [0.05], [0.1], [0.1]]], axis=1).astype(np.float32))
    plain = CDPRVecEnv(2, ROBOT, RESIDUAL.with_options(dt_obs=False), seed=0)
    assert plain.observation_space.shape == (21,)


def test_bad_configurations_say_what_is_wrong():
    with pytest.raises(ValueError, match="needs task 'track'"):
        TaskConfig(base="model_based")
    with pytest.raises(ValueError, match="base must be"):
        TaskConfig(task="track", target_velocity_obs=True, base="pid")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="residual_accel must be > 0"):
        RESIDUAL.with_options(residual_accel=0.0)
    with pytest.raises(PolicyError, match="needs base"):
        gains_table({"controller": "pid", "gains": {}})
    with pytest.raises(PolicyError, match="no gains table"):
        gains_table({"controller": "model_based"})
    with pytest.raises(PolicyError, match="not model-based gains"):
        gains_table({"controller": "model_based", "gains": {"0.1": {"kp": -1.0}}})
    plain = TaskConfig(task="track", target_velocity_obs=True)
    with pytest.raises(PolicyError, match="not a residual policy"):
        ResidualPolicyController(ROBOT, network(12), plain, read_table(ModelBasedGains))


def test_create_picks_the_controller_of_the_config():
    table = {"controller": "model_based",
             "gains": {"0.1": {"kp": 70.0, "kd": 13.0, "ki": 0.0}}}
    made = make_policy_controller(ROBOT, network(RESIDUAL.obs_dim), RESIDUAL, base=table)
    assert isinstance(made, ResidualPolicyController)
    assert made.gains == {0.1: ModelBasedGains(kp=70.0, kd=13.0, ki=0.0)}


def test_the_residual_bound_shrinks_with_the_square_of_slower_periods():
    from cdpr_ros.rl.residual_task import residual_gain

    scaled = RESIDUAL.with_options(residual_accel=3.0, residual_dt_ref=0.1)
    assert [residual_gain(scaled, dt) for dt in (0.02, 0.1)] == [3.0, 3.0]
    assert residual_gain(scaled, 0.2) == pytest.approx(0.75)
    assert residual_gain(scaled, 0.3) == pytest.approx(1.0 / 3.0)
    assert residual_gain(RESIDUAL.with_options(residual_accel=3.0), 0.3) == 3.0
    with pytest.raises(ValueError, match="residual_dt_ref must be > 0"):
        RESIDUAL.with_options(residual_dt_ref=0.0)
    # the node's controller applies the same bound at the period it is given
    full = PolicyNetwork([(np.zeros((scaled.obs_dim, 3), np.float32), np.ones(3, np.float32))],
                         [None], "clip", low=-np.ones(3), high=np.ones(3))
    controller = ResidualPolicyController(ROBOT, full, scaled, read_table(ModelBasedGains))
    state, setpoint = State([0.0, 0.0, 1.0], [0, 0, 0]), Setpoint([0.0, 0.0, 1.0])
    controller.compute(state, setpoint, 0.3)
    plain = ModelBasedController(ROBOT, load_table(ModelBasedGains, None, 0.3))
    plain.compute(state, setpoint, 0.3)
    np.testing.assert_allclose(controller.commanded_accel - plain.commanded_accel,
                               np.full(3, 1.0 / 3.0), atol=1e-12)
