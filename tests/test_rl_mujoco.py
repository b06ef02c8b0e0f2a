"""The env and the batched VecEnv on the MuJoCo plant (``TaskConfig(mode="mujoco")``): reset and
step on the box, the same observations as the fine plant on the point model, domain
randomisation and masked auto-resets, a step out of bounds undone whole, the rollout stepper
equal to the Python loop bit for bit, and a tiny PPO run."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.kinematics import static_tensions
from cdpr_ros.model.mujoco_model import build_model
from cdpr_ros.model.mujoco_plant import MujocoPlant, constraint_free
from cdpr_ros.model.plants import ALL_PLANTS
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.rl.env import CDPREnv, CDPRVecEnv
from cdpr_ros.rl.task import TASK_PLANTS, CDPRTask, TaskConfig

CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05], [-0.05, 0.05, 0.05]]
BOX = {"size": [0.1, 0.1, 0.1], "attachments": CORNERS}
DRUMS = {"pulleys": True, "drum_inertia": 1e-4, "cable_stiffness": 2e4}
STATE = ("position", "velocity", "orientation", "angular_velocity", "cable_lengths",
         "cable_tensions", "applied")


def robot_with(**sections) -> RobotDescription:
    data = load_robot().to_dict()
    data.update(sections)
    return RobotDescription.from_dict(data)


def hover_actions(robot: RobotDescription, position: np.ndarray, rng: np.random.Generator,
                  noise: float = 0.1) -> np.ndarray:
    """Actions (N, 4) of the tensions that hold a point mass at ``position`` (N, 3), plus
    uniform noise of ``noise`` (action units: 0.1 is 0.75 N)."""
    t = static_tensions(robot, position)
    a = 2.0 * (t - robot.tension_min) / (robot.tension_max - robot.tension_min) - 1.0
    return (a + rng.uniform(-noise, noise, a.shape)).astype(np.float32)


def test_the_task_takes_every_plant():
    assert TASK_PLANTS == ALL_PLANTS
    with pytest.raises(ValueError, match=r"mode must be one of .*'mujoco'.*, got 'mujuco'"):
        TaskConfig(mode="mujuco")


def test_the_env_resets_and_steps_the_box():
    robot = robot_with(end_effector=BOX)
    env = CDPREnv(robot, mode="mujoco")
    plant = env.task.plant
    assert isinstance(plant, MujocoPlant) and plant.stepper == "rollout"
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9,) and np.all(np.isfinite(obs))
    assert np.array_equal(plant.orientation[0], [1.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    tilted = False
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(
            hover_actions(robot, obs[None, :3].astype(np.float64), rng)[0])
        assert obs.shape == (9,) and np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert info["tensions"].shape == (4,) and np.all(np.isfinite(plant.orientation))
        tilted |= bool(plant.tilt[0] > 1e-3)  # point-mass tensions turn the box
        if terminated or truncated:
            break
    assert tilted
    obs, _ = env.reset(options={"position": [0.2, 0.1, 1.0], "target": [0.0, 0.0, 1.2]})
    assert np.array_equal(plant.position[0], [0.2, 0.1, 1.0]) and plant.tilt[0] == 0.0
    assert np.allclose(obs[6:9], [0.0, 0.0, 1.2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_point_model_gives_the_fine_plants_observations(seed):
    """MuJoCo's RK4 and the fine plant's velocity Verlet (1 ms) agree to < 1e-6 m over an
    episode; the reward is a function of the positions, so it agrees to what that bounds."""
    robot = load_robot()
    envs = {mode: CDPREnv(robot, mode=mode) for mode in ("fine", "mujoco")}
    obs = {mode: env.reset(seed=seed)[0] for mode, env in envs.items()}
    assert np.array_equal(obs["fine"], obs["mujoco"])
    rng = np.random.default_rng(seed)
    bound = 105.0 * np.sqrt(3.0) * 1e-6 / robot.workspace.diagonal  # |d reward| per 1e-6 m
    taken = 0
    while taken < 40:
        taken += 1
        actions = hover_actions(robot, obs["fine"][None, :3].astype(np.float64), rng)[0]
        out = {mode: env.step(actions) for mode, env in envs.items()}
        obs = {mode: o[0] for mode, o in out.items()}
        np.testing.assert_allclose(obs["mujoco"], obs["fine"], rtol=0, atol=1e-6)
        plants = [envs[mode].task.plant for mode in ("fine", "mujoco")]
        np.testing.assert_allclose(plants[1].position, plants[0].position, rtol=0, atol=1e-6)
        assert abs(out["mujoco"][1] - out["fine"][1]) <= bound
        assert out["mujoco"][2:4] == out["fine"][2:4]
        if out["fine"][2] or out["fine"][3]:
            break
    assert taken == 33 and out["fine"][3]  # a whole episode: truncated after 33 steps


def test_the_vecenv_matches_the_fine_plant_through_masked_resets_and_mass_randomisation():
    """Robots hover (tensions for their true mass, a little noise); robot i lets go from step
    3 + 4 i until it falls out of the bounds (free fall: exact in both integrators), so the
    auto-resets come robot by robot, each with a new mass."""
    robot = load_robot()
    config = TaskConfig(mass_range=0.3)
    n = 6
    vecs = {mode: CDPRVecEnv(n, robot, config.with_options(mode=mode), seed=5)
            for mode in ("fine", "mujoco")}
    obs = {mode: vec.reset() for mode, vec in vecs.items()}
    rng = np.random.default_rng(5)
    fell = np.zeros(n, dtype=bool)
    resets = []
    for step in range(40):
        scale = vecs["fine"].task.plant.mass_scale
        assert scale is not None and np.ptp(scale) > 0
        hover = static_tensions(robot, obs["fine"][:, :3].astype(np.float64)) * scale
        actions = 2.0 * hover / robot.tension_max - 1.0 + rng.uniform(-0.05, 0.05, (n, 4))
        actions[(np.arange(n) * 4 + 3 <= step) & ~fell] = -1.0
        out = {mode: vec.step(actions.astype(np.float32)) for mode, vec in vecs.items()}
        obs = {mode: o[0] for mode, o in out.items()}
        np.testing.assert_allclose(obs["mujoco"], obs["fine"], rtol=0, atol=1e-6)
        done = out["fine"][2]
        assert np.array_equal(out["mujoco"][2], done)
        assert np.array_equal(vecs["mujoco"].task.plant.mass_scale, scale if not np.any(done)
                              else vecs["fine"].task.plant.mass_scale)
        fell |= done
        if np.any(done):
            resets.append(tuple(np.flatnonzero(done)))
    assert fell.all() and len(resets) >= 4 and max(map(len, resets)) <= 2  # robot by robot


@pytest.mark.parametrize("sections", [{}, {"end_effector": BOX}], ids=["point", "box"])
def test_a_scaled_mass_moves_as_a_model_built_with_that_mass(sections):
    """scale_mass and Realism.mass_error reach the mass matrix, not only gravity (MuJoCo
    derives dof_M0 from the masses at compile time: mj_setConst)."""
    robot = robot_with(**sections)
    heavy = robot_with(**sections, mass=1.25 * load_robot().mass)
    plants = [MujocoPlant(robot, 1, realism=Realism(mass_error=0.25)), MujocoPlant(heavy, 1),
              MujocoPlant(robot, 1)]
    plants[2].scale_mass(np.array([1.25]))
    rng = np.random.default_rng(1)
    for plant in plants:
        plant.reset([[0.1, -0.2, 1.2]])
    for _ in range(5):
        tensions = rng.uniform(2.0, 12.0, (1, 4))
        for plant in plants:
            plant.step(tensions, 0.1)
    for plant in (plants[0], plants[2]):
        np.testing.assert_allclose(plant.position, plants[1].position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(plant.orientation, plants[1].orientation, rtol=0, atol=1e-12)
    assert np.max(np.abs(plants[1].position - MujocoPlant(robot, 1).position)) > 0.1


def test_a_step_out_of_the_bounds_puts_the_whole_body_state_back():
    robot = robot_with(end_effector=BOX)
    task = CDPRTask(robot, TaskConfig(mode="mujoco"), n=2, seed=0)
    task.reset()
    plant = task.plant
    assert isinstance(plant, MujocoPlant)
    rng = np.random.default_rng(0)
    for _ in range(3):  # tilt and spin the box a little
        task.step_tensions(task.action_to_tensions(
            hover_actions(robot, plant.position, rng, noise=0.0)))
    assert np.all(plant.tilt > 1e-3) and np.all(np.abs(plant.angular_velocity) > 0)
    plant.velocity[0] = [0.0, 0.0, 50.0]  # robot 0 leaves the bounds in this step
    before = plant.save_state()
    state = {name: getattr(plant, name).copy() for name in STATE}
    *_, out = task.step_tensions(task.action_to_tensions(np.zeros((2, 4))))
    assert list(out) == [True, False]
    assert np.array_equal(plant.save_state()[0], before[0])
    assert not np.array_equal(plant.save_state()[1], before[1])
    for name in STATE:
        assert np.array_equal(getattr(plant, name)[0], state[name][0]), name
    with pytest.raises(ValueError, match=r"expected a saved state of shape \(2, \d+\), got"):
        plant.restore_state(before[:1])


def drive(plant: MujocoPlant, seed: int = 0) -> list[dict[str, np.ndarray]]:
    """Every state array after each of a sequence of steps (two periods, mass scales, a
    masked reset, a brake), for equality checks."""
    rng = np.random.default_rng(seed)
    n = plant.n
    ws = plant.robot.workspace
    plant.reset(rng.uniform(ws.low + 0.4, ws.high - 0.4, (n, 3)), rng.normal(0, 0.1, (n, 3)))
    plant.scale_mass(np.linspace(0.8, 1.2, n))
    states = []
    for k in range(6):
        if k == 3:
            mask = np.arange(n) % 2 == 0
            plant.reset(rng.uniform(ws.low + 0.4, ws.high - 0.4, (n, 3)), mask=mask)
            plant.scale_mass(1.1, mask)
            plant.velocity[:, 2] += 0.05  # written into the state, as the simulator's brake
        plant.step(rng.uniform(2.0, 12.0, (n, 4)), 0.1 if k % 2 else 0.03)
        states.append({name: getattr(plant, name).copy() for name in STATE})
    return states


@pytest.mark.parametrize("sections", [{}, {"end_effector": BOX},
                                      {"end_effector": BOX, "transmission": DRUMS}],
                         ids=["point", "box", "drums"])
def test_the_rollout_stepper_is_the_loop_and_one_robot_alone_bit_for_bit(sections):
    robot = robot_with(**sections)
    n = 5
    batched = MujocoPlant(robot, n)
    assert batched.stepper == "rollout"
    loop = MujocoPlant(robot, n)
    loop.stepper = "loop"
    got, want = drive(batched), drive(loop)
    for a, b in zip(got, want, strict=True):
        for name in STATE:
            assert np.array_equal(a[name], b[name]), name
    assert np.all(np.isfinite(got[-1]["position"]))
    assert not np.array_equal(got[-1]["position"], got[0]["position"])
    # robot 2 of the batch is the same as robot 2 stepped alone (nthread 0 against a pool)
    alone = MujocoPlant(robot, 1)
    rng = np.random.default_rng(0)
    ws = robot.workspace
    start = rng.uniform(ws.low + 0.4, ws.high - 0.4, (n, 3))
    velocity = rng.normal(0, 0.1, (n, 3))
    batched.reset(start, velocity)
    batched.scale_mass(np.ones(n))
    alone.reset(start[2:3], velocity[2:3])
    for _ in range(3):
        tensions = rng.uniform(2.0, 12.0, (n, 4))
        batched.step(tensions, 0.1)
        alone.step(tensions[2:3], 0.1)
        for name in STATE:
            assert np.array_equal(getattr(batched, name)[2], getattr(alone, name)[0]), name


def test_models_the_rollout_cannot_step_exactly_run_the_loop():
    assert constraint_free(build_model(robot_with(end_effector=BOX)).model)
    friction = robot_with(end_effector=BOX, transmission={**DRUMS, "drum_friction": 0.1})
    assert not constraint_free(build_model(friction).model)
    assert MujocoPlant(friction, 2).stepper == "loop"
    damped = robot_with(end_effector=BOX, transmission={**DRUMS, "cable_damping": 5.0})
    assert MujocoPlant(damped, 2).stepper == "loop"  # its damping is set before each step


def test_a_tiny_ppo_run_trains_on_the_mujoco_plant(tmp_path):
    from cdpr_ros.paths import config_dir
    from cdpr_ros.policy.controller import load_policy
    from cdpr_ros.rl.training import TrainSpec, train

    spec = TrainSpec.from_yaml(config_dir() / "train" / "ppo_track.yaml")
    spec.name = "tiny_ppo_mujoco"
    spec.n_envs = 4
    spec.env["mode"] = "mujoco"
    spec.hyperparams.update(n_steps=32, batch_size=64, n_epochs=1)
    entry = train(spec, tmp_path / "policies", tmp_path / "log", total_timesteps=256,
                  progress=False)
    assert entry["steps"] >= 256 and entry["env"]["mode"] == "mujoco"
    model, loaded = load_policy("tiny_ppo_mujoco", tmp_path / "policies")
    assert loaded["sha256"] == entry["sha256"]
    obs = CDPRVecEnv(2, config=TaskConfig(**loaded["env"]), seed=0).reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2, 4) and np.all(np.isfinite(action))
