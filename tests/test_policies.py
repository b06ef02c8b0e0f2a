"""Shipped policies: manifest checks, the exact fast inference path, refusal of bad files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import policies_dir
from cdpr_ros.policy.controller import FastPolicy, PolicyController, config_from_entry, load_policy
from cdpr_ros.rl.manifest import PolicyError, read_manifest, sha256_mismatch
from cdpr_ros.rl.tasks import make_task

ROBOT = load_robot()
SHIPPED = sorted(read_manifest()["policies"])


def test_at_least_one_policy_ships():
    assert "trpo" in SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_fast_path_equals_predict(name):
    model, entry = load_policy(name)
    fast = FastPolicy(model)
    task = make_task(ROBOT, config_from_entry(entry), n=256, seed=0)
    obs = task.reset()
    want, _ = model.predict(obs, deterministic=True)
    got = fast(obs)
    if entry["action_space"]["type"] == "MultiDiscrete":
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    one = obs[0]  # and one observation at a time, as in the control loop
    np.testing.assert_allclose(fast(one), model.predict(one, deterministic=True)[0], atol=1e-5)


@pytest.mark.parametrize("name", SHIPPED)
def test_manifest_entry_describes_the_zip(name):
    model, entry = load_policy(name)
    config = config_from_entry(entry)
    assert entry["dt"] == config.dt and entry["integration_mode"] in ("fine", "paper")
    assert entry["steps"] > 0 and entry["wall_time_s"] > 0
    assert entry["observation_space"]["shape"] == [config.obs_dim]
    plain = 12 if config.task == "track" else 9
    assert config.obs_dim == (21 if config.base == "model_based" else plain) + config.dt_obs
    controller = PolicyController.from_name(ROBOT, name)
    t = controller.compute(*_state_and_setpoint(), config.dt)
    assert t.shape == (4,) and np.all((t >= 0) & (t <= 15))


def _state_and_setpoint():
    from cdpr_ros.control.base import Setpoint, State

    return State(np.array([0.0, 0.0, 1.0]), np.zeros(3)), Setpoint(np.array([0.2, 0.1, 1.1]))


@pytest.fixture
def policy_copy(tmp_path):
    shutil.copy(policies_dir() / "trpo.zip", tmp_path / "trpo.zip")
    data = read_manifest()
    (tmp_path / "manifest.json").write_text(json.dumps(
        {"policies": {"trpo": data["policies"]["trpo"]}}))
    return tmp_path


def test_unknown_name_is_refused(policy_copy):
    with pytest.raises(PolicyError, match="no policy named 'sac'.*known: trpo"):
        load_policy("sac", policy_copy)


def test_missing_zip_is_refused(policy_copy):
    (policy_copy / "trpo.zip").unlink()
    with pytest.raises(PolicyError, match="missing"):
        load_policy("trpo", policy_copy)


def test_corrupt_zip_is_refused(policy_copy):
    data = bytearray((policy_copy / "trpo.zip").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (policy_copy / "trpo.zip").write_bytes(bytes(data))
    with pytest.raises(PolicyError, match="sha256"):
        load_policy("trpo", policy_copy)


def test_sha256_mismatch_names_the_problem(policy_copy):
    entry = read_manifest(policy_copy)["policies"]["trpo"]
    assert sha256_mismatch(policy_copy / "trpo.zip", entry) is None
    wrong = sha256_mismatch(policy_copy / "trpo.zip", {**entry, "sha256": "0" * 64})
    assert wrong is not None and f"the manifest says {'0' * 64}" in wrong
    assert sha256_mismatch(policy_copy / "other.zip", entry) == (
        f"file {policy_copy / 'other.zip'} is missing")


def test_unknown_algorithm_in_the_manifest_is_refused(policy_copy):
    path = policy_copy / "manifest.json"
    data = json.loads(path.read_text())
    data["policies"]["trpo"]["algo"] = "a2c"
    path.write_text(json.dumps(data))
    with pytest.raises(PolicyError, match="policy 'trpo': unknown algorithm 'a2c'"):
        load_policy("trpo", policy_copy)


def test_spaces_mismatch_is_refused(policy_copy):
    path = policy_copy / "manifest.json"
    data = json.loads(path.read_text())
    data["policies"]["trpo"]["observation_space"]["shape"] = [12]
    path.write_text(json.dumps(data))
    with pytest.raises(PolicyError, match="observation_space"):
        load_policy("trpo", policy_copy)


def test_broken_manifest_is_refused(policy_copy):
    (policy_copy / "manifest.json").write_text("{not json")
    with pytest.raises(PolicyError, match="not valid JSON"):
        load_policy("trpo", policy_copy)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_meets_its_manifest_thresholds(name):
    """The circle in both protocols (the spirals' figures are in the manifest too)."""
    from cdpr_ros.evaluation.protocols import run_timed, run_waypoints
    from cdpr_ros.reference.trajectories import make_timed, waypoints

    entry = read_manifest()["policies"][name]
    thresholds = entry["thresholds"]
    controller = PolicyController.from_name(ROBOT, name)
    wp = run_waypoints(controller, ROBOT, waypoints("circle"))
    assert wp.rms <= thresholds["waypoint_circle_rms_m"]
    timed = run_timed(controller, ROBOT, make_timed("circle"), dt=0.1)
    assert timed.rms <= thresholds["timed_circle_rms_m"]
