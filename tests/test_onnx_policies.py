"""Policies exported to ONNX and run by onnxruntime: the same actions as SB3's predict (the
head included: clipping, squashing, arg-max), reproducible files, trust as for the weights."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import policies_dir
from cdpr_ros.policy.controller import config_from_entry, load_policy
from cdpr_ros.policy.factory import policy_from_file
from cdpr_ros.policy.file_format import load_policy_file
from cdpr_ros.policy.onnx_format import OnnxNetwork, network_to_onnx
from cdpr_ros.rl.manifest import PolicyError, read_manifest, sha256
from cdpr_ros.rl.tasks import make_task

ROBOT = load_robot()
SHIPPED = sorted(read_manifest()["policies"])
# |ONNX - predict| per action. The ONNX graph computes in float64, SB3 in float32: what is left
# is predict's own float32 rounding, < 1e-6 on the 64-wide actors over task resets and uniform
# draws from the observation box (measured: at most 7.5e-7), but about 3e-5 on the [400, 300]
# TD3 / DDPG actors and 1.04e-6 on ppo_residual, whose box spans +-1000 (the numpy export, also
# float32, is further from predict on all three: 5.3e-5, 2.5e-5, 2.7e-6).
BOUND = {"td3": 5e-5, "ddpg": 5e-5, "ppo_residual": 2e-6}


def observations(entry: dict, n: int = 2048) -> np.ndarray:
    """Task resets and uniform draws over the observation box (float32)."""
    space = entry["observation_space"]
    rng = np.random.default_rng(1)
    return np.concatenate([
        make_task(ROBOT, config_from_entry(entry), n=n, seed=0).reset(),
        rng.uniform(space["low"], space["high"], (n, len(space["low"]))).astype(np.float32)])


@pytest.mark.parametrize("name", SHIPPED)
def test_onnx_equals_predict(name):
    model, entry = load_policy(name)
    onnx = load_policy_file(name, runtime="onnxruntime").network
    assert isinstance(onnx, OnnxNetwork)
    obs = observations(entry)
    want, _ = model.predict(obs, deterministic=True)
    got = onnx(obs)
    if entry["action_space"]["type"] == "MultiDiscrete":
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, want)
    else:
        bound = BOUND.get(name, 1e-6)
        np.testing.assert_allclose(got, want, rtol=0, atol=bound)
        low, high = np.asarray(entry["action_space"]["low"]), entry["action_space"]["high"]
        assert np.all(got >= low) and np.all(got <= np.asarray(high))  # the head clipped
    single = onnx(obs[0])  # one observation at a time, as in the control loop
    np.testing.assert_array_equal(single, got[0])


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_onnx_files_are_what_export_writes(name):
    entry = read_manifest()["policies"][name]
    export = entry["export"]
    assert export["onnx"] == f"{name}.onnx"
    path = policies_dir() / export["onnx"]
    assert sha256(path) == export["onnx_sha256"]
    network = load_policy_file(name).network
    assert network_to_onnx(network, name) == path.read_bytes()  # deterministic bytes


def test_a_controller_runs_the_same_on_either_runtime():
    state_setpoint = _state_and_setpoint()
    for name in ("ppo_track", "ppo_residual", "ppo_discrete"):
        a = policy_from_file(ROBOT, name)
        b = policy_from_file(ROBOT, name, runtime="onnxruntime")
        np.testing.assert_allclose(b.compute(*state_setpoint, a.config.dt),
                                   a.compute(*state_setpoint, a.config.dt), rtol=0, atol=1e-5)


def _state_and_setpoint() -> tuple:
    from cdpr_ros.control.base import Setpoint, State

    return State(np.array([0.0, 0.0, 1.0]), np.zeros(3)), Setpoint(np.array([0.2, 0.1, 1.1]))


def _copy(tmp_path: Path, name: str = "trpo") -> Path:
    entry = read_manifest()["policies"][name]
    for key in ("spec", "weights", "onnx"):
        shutil.copy(policies_dir() / entry["export"][key], tmp_path / entry["export"][key])
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"policies": {"mine": entry}}))
    return manifest


def test_a_changed_onnx_file_is_refused(tmp_path):
    manifest = _copy(tmp_path)
    onnx = tmp_path / "trpo.onnx"
    onnx.write_bytes(onnx.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(PolicyError, match=r"sha256 of .*trpo\.onnx is .*manifest.json says"):
        load_policy_file("mine", manifest, runtime="onnxruntime")
    load_policy_file("mine", manifest)  # the numpy runtime does not read it


def test_an_onnx_file_of_another_network_is_refused_even_when_listed(tmp_path):
    manifest = _copy(tmp_path)
    other = load_policy_file("ppo").network  # same shapes as trpo, other weights
    (tmp_path / "trpo.onnx").write_bytes(network_to_onnx(other, "ppo"))
    data = json.loads(manifest.read_text())
    data["policies"]["mine"]["export"]["onnx_sha256"] = sha256(tmp_path / "trpo.onnx")
    manifest.write_text(json.dumps(data))
    with pytest.raises(PolicyError, match="does not compute the policy its weights file holds"):
        load_policy_file("mine", manifest, runtime="onnxruntime")
    (tmp_path / "trpo.onnx").write_bytes(b"not a graph")
    data["policies"]["mine"]["export"]["onnx_sha256"] = sha256(tmp_path / "trpo.onnx")
    manifest.write_text(json.dumps(data))
    with pytest.raises(PolicyError, match="cannot be loaded by onnxruntime"):
        load_policy_file("mine", manifest, runtime="onnxruntime")


def test_without_an_onnx_export_or_with_a_bad_runtime_the_error_says_so(tmp_path):
    manifest = _copy(tmp_path)
    data = json.loads(manifest.read_text())
    for key in ("onnx", "onnx_sha256"):
        del data["policies"]["mine"]["export"][key]
    manifest.write_text(json.dumps(data))
    with pytest.raises(PolicyError, match=r"has no ONNX export \(run: cdpr-train export mine\)"):
        load_policy_file("mine", manifest, runtime="onnxruntime")
    with pytest.raises(PolicyError, match="runtime must be one of numpy, onnxruntime"):
        load_policy_file("trpo", runtime="tensorrt")
    assert load_policy_file(str(policies_dir() / "trpo.onnx")).name == "trpo"  # a listed path
