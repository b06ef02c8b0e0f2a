"""The pickle-free policy format: exports equal SB3, only listed files load, nothing unpickled.

Malicious and corrupt files are real files: an SB3 zip whose pickle would create a file, an
``.npz`` holding a pickled object array, a corrupt export whose sha256 matches the manifest that
lists it. The node cases run the installed ``policy_controller`` as a real process and change
its parameters through a real rclpy client.
"""

from __future__ import annotations

import base64
import hashlib
import json
import pickle
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import policies_dir
from cdpr_ros.policy.controller import FastPolicy, config_from_entry, load_policy
from cdpr_ros.policy.export import export_policy
from cdpr_ros.policy.factory import policy_from_file
from cdpr_ros.policy.file_format import load_policy_file
from cdpr_ros.rl.manifest import PolicyError, read_manifest
from cdpr_ros.rl.tasks import make_task

ROBOT = load_robot()
SHIPPED = sorted(read_manifest()["policies"])


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class CreateFile:
    """A harmless payload: unpickling it creates ``path`` (as any code could run instead)."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def malicious_zip(folder: Path, marker: Path) -> Path:
    """trpo.zip with a cloudpickled payload in its ``data``, listed (sha256 and all) in a
    manifest beside it: what the issue showed running at start-up and through set_parameters."""
    src = policies_dir() / "trpo.zip"
    out = folder / "evil.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "data":
                doc = json.loads(data)
                blob = base64.b64encode(pickle.dumps(CreateFile(marker))).decode()
                doc["policy_class"] = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": blob}
                data = json.dumps(doc).encode()
            zout.writestr(item, data)
    entry = {**read_manifest()["policies"]["trpo"], "file": out.name, "sha256": sha(out)}
    entry.pop("export")
    (folder / "manifest.json").write_text(json.dumps({"policies": {"evil": entry}}))
    return out


def export_copy(folder: Path, name: str = "trpo", listed_as: str = "mine") -> Path:
    """The shipped export of ``name`` copied to ``folder`` with a manifest listing it."""
    entry = read_manifest()["policies"][name]
    for key in ("spec", "weights"):
        shutil.copy(policies_dir() / entry["export"][key], folder / entry["export"][key])
    (folder / "manifest.json").write_text(json.dumps({"policies": {listed_as: entry}}))
    return folder / "manifest.json"


def relist(manifest: Path, name: str = "mine") -> None:
    """Make the manifest's sha256s match whatever the export files now hold."""
    data = json.loads(manifest.read_text())
    export = data["policies"][name]["export"]
    for key in ("spec", "weights"):
        export[f"{key}_sha256"] = sha(manifest.parent / export[key])
    manifest.write_text(json.dumps(data))


# ------------------------------------------------------------------------ the format itself
@pytest.mark.parametrize("name", SHIPPED)
def test_export_equals_predict_and_the_zip_path(name):
    """4096 observations (task resets and uniform over the observation box): the export
    gives SB3's deterministic predict() within float32 rounding (discrete: the same levels),
    and exactly FastPolicy's output, so offline figures computed from the zip hold for the
    export. The rounding: numpy's and torch's float32 matrix products sum in different orders
    (different BLAS kernels); with numpy 2.4 the [400, 300] TD3 actors differ by up to 5.5e-5
    in an action (either is as far from the float64 product), the 64-wide ones by < 1e-6."""
    model, entry = load_policy(name)
    exported = load_policy_file(name)
    space = entry["observation_space"]
    rng = np.random.default_rng(1)
    obs = np.concatenate([
        make_task(ROBOT, config_from_entry(entry), n=2048, seed=0).reset(),
        rng.uniform(space["low"], space["high"], (2048, len(space["low"]))).astype(np.float32)])
    want, _ = model.predict(obs, deterministic=True)
    got = exported.network(obs)
    if entry["action_space"]["type"] == "MultiDiscrete":
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-4)
    np.testing.assert_array_equal(got, FastPolicy(model)(obs))
    assert exported.config == config_from_entry(entry)
    assert exported.spec["dt"] == entry["dt"]


@pytest.mark.parametrize("name", SHIPPED)
def test_manifest_lists_every_export_with_its_sha256(name):
    entry = read_manifest()["policies"][name]
    export = entry["export"]
    assert export["spec"] == f"{name}.policy.json" and export["weights"] == f"{name}.npz"
    for key in ("spec", "weights"):
        assert sha(policies_dir() / export[key]) == export[f"{key}_sha256"]
    assert (policies_dir() / entry["file"]).is_file()  # the zip stays, for training/offline


def test_export_is_reproducible(tmp_path):
    """Exporting the shipped zip again gives byte-identical files (fixed zip timestamps)."""
    shutil.copy(policies_dir() / "trpo.zip", tmp_path / "trpo.zip")
    entry = {k: v for k, v in read_manifest()["policies"]["trpo"].items() if k != "export"}
    (tmp_path / "manifest.json").write_text(json.dumps({"policies": {"trpo": entry}}))
    assert export_policy("trpo", tmp_path) == read_manifest()["policies"]["trpo"]["export"]


NO_TORCH = r"""
import importlib.abc, json, sys
BLOCKED = ("torch", "stable_baselines3", "sb3_contrib")

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked in this test")
        return None

sys.meta_path.insert(0, Block())
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.policy.factory import policy_from_file
from cdpr_ros.model.robot import load_robot
from cdpr_ros.nodes.policy_controller import PolicyControllerNode
robot = load_robot()
names = json.loads(sys.argv[1])
for name in names:
    for runtime in ("numpy", "onnxruntime"):
        c = policy_from_file(robot, name, runtime=runtime)
        t = c.compute(State(np.array([0.0, 0.0, 1.0]), np.zeros(3)),
                      Setpoint(np.array([0.2, 0.1, 1.1])), c.config.dt)
        assert t.shape == (4,) and np.all((t >= 0) & (t <= 15)), (name, runtime, t)
ctx = rclpy.Context()
rclpy.init(context=ctx)
ok = True
for runtime in ("numpy", "onnxruntime"):
    node = PolicyControllerNode(context=ctx,
                                parameter_overrides=[Parameter("runtime", value=runtime)])
    results = [r.successful for r in node.set_parameters([Parameter("policy", value=names[-1])])]
    ok = ok and results == [True] and node.controller.name == names[-1]
    ok = ok and type(node.controller.fast).__name__ == (
        "OnnxNetwork" if runtime == "onnxruntime" else "PolicyNetwork")
    node.destroy_node()
rclpy.shutdown(context=ctx)
leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
print(json.dumps({"ok": ok, "leaked": leaked}))
"""


@pytest.mark.ros
def test_node_runtime_needs_no_torch_nor_sb3(ros_env):
    """Every shipped export loads and runs on both runtimes (numpy, onnxruntime), and the
    node starts and switches policy on each, with torch, stable_baselines3 and sb3_contrib
    unimportable."""
    run = subprocess.run([sys.executable, "-c", NO_TORCH, json.dumps(SHIPPED)], env=ros_env,
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    assert json.loads(run.stdout.splitlines()[-1]) == {"ok": True, "leaked": []}


# ------------------------------------------------------------------------ trust and refusal
def test_sb3_zip_is_never_loaded(tmp_path):
    marker = tmp_path / "pwned"
    evil = malicious_zip(tmp_path, marker)
    for value in (str(evil), str(policies_dir() / "trpo.zip")):
        with pytest.raises(PolicyError, match="SB3 zip unpickles code"):
            load_policy_file(value, tmp_path / "manifest.json")  # even a trusted manifest's
    assert not marker.exists()


def test_a_neighbouring_manifest_does_not_make_a_file_trusted(tmp_path):
    manifest = export_copy(tmp_path)
    with pytest.raises(PolicyError, match="is not listed in .*manifest.json: only files listed"):
        load_policy_file(str(tmp_path / "trpo.policy.json"))
    loaded = load_policy_file(str(tmp_path / "trpo.policy.json"), manifest)  # named: trusted
    assert loaded.name == "mine" and loaded.manifest == manifest
    assert load_policy_file("mine", tmp_path).spec_path == tmp_path / "trpo.policy.json"
    np.testing.assert_array_equal(loaded.network.layers[0][0],
                                  load_policy_file("trpo").network.layers[0][0])
    export_copy(tmp_path, listed_as="trpo")
    with pytest.raises(PolicyError, match="policy 'trpo' is listed in both .*give its file"):
        load_policy_file("trpo", manifest)


def test_names_resolve_through_the_manifests(tmp_path):
    assert load_policy_file("trpo").spec_path == policies_dir() / "trpo.policy.json"
    assert load_policy_file(str(policies_dir() / "ppo.npz")).name == "ppo"
    with pytest.raises(PolicyError, match="no policy named 'sac' .*known: .*trpo"):
        load_policy_file("sac")
    with pytest.raises(PolicyError, match="trusted manifest .* not found"):
        load_policy_file("trpo", tmp_path / "nothing.json")


@pytest.mark.parametrize("damage", ["flip", "truncate", "pickle", "shape", "spec"])
def test_corrupt_export_with_matching_sha_is_refused(tmp_path, damage):
    """The manifest's sha256s match the damaged files: the content check refuses them."""
    manifest = export_copy(tmp_path)
    weights, spec = tmp_path / "trpo.npz", tmp_path / "trpo.policy.json"
    marker = tmp_path / "pwned"
    if damage == "flip":
        data = bytearray(weights.read_bytes())
        data[len(data) // 2: len(data) // 2 + 64] = b"\xff" * 64
        weights.write_bytes(bytes(data))
    elif damage == "truncate":
        weights.write_bytes(weights.read_bytes()[:1000])
    elif damage == "pickle":  # an object array is stored as a pickle inside the .npz
        arrays = dict(np.load(weights))
        arrays["w0"] = np.array([CreateFile(marker)], dtype=object)
        np.savez(weights, **arrays)
    elif damage == "shape":
        arrays = dict(np.load(weights))
        arrays["w1"] = arrays["w1"][:-1]
        np.savez(weights, **arrays)
    else:
        doc = json.loads(spec.read_text())
        doc["observation_space"]["shape"] = [12]
        spec.write_text(json.dumps(doc))
    relist(manifest)
    with pytest.raises(PolicyError) as err:
        load_policy_file("mine", manifest)
    want = {"flip": "cannot read weights", "truncate": "cannot read weights",
            "pickle": "cannot read weights", "shape": "does not fit",
            "spec": "observation_space does not match"}[damage]
    assert want in str(err.value), str(err.value)
    assert not marker.exists()


def test_changed_file_is_refused_by_sha(tmp_path):
    manifest = export_copy(tmp_path)
    (tmp_path / "trpo.npz").write_bytes((policies_dir() / "ppo.npz").read_bytes())
    with pytest.raises(PolicyError, match="sha256 of .*trpo.npz is .* says"):
        policy_from_file(ROBOT, str(tmp_path / "trpo.policy.json"), manifest)


# ------------------------------------------------------------------------ the node, for real
def start(graph, name, **params):
    from cdpr_ros.orchestration.graph import NodeProcess

    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, params=params))


@pytest.mark.ros
def test_malicious_zip_by_path_at_start_up_is_refused(graph, tmp_path):
    marker = tmp_path / "pwned"
    evil = malicious_zip(tmp_path, marker)
    proc = start(graph, "policy_controller", policy=str(evil))
    deadline = time.monotonic() + 60
    while proc.running and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not proc.running, "the node started with an SB3 zip"
    assert proc.proc.returncode != 0
    assert "SB3 zip unpickles code" in proc.log() and str(evil) in proc.log()
    assert not marker.exists()


@pytest.mark.ros
def test_runtime_policy_changes_refuse_bad_files_and_switch_good_ones(graph, tmp_path):
    """Through set_parameters from a peer: a malicious zip (its neighbouring manifest lists
    it), an unlisted copy and a corrupt export whose sha matches the trusted manifest are all
    refused with the reason, ``policy`` still names the running one; then a real switch."""
    from cdpr_msgs.msg import CableForces
    from rclpy.qos import QoSProfile

    from cdpr_ros.orchestration.graph import GraphClient, wait_until

    marker = tmp_path / "pwned"
    evil = malicious_zip(tmp_path, marker)
    trusted = tmp_path / "trusted"
    trusted.mkdir()
    manifest = export_copy(trusted)
    data = bytearray((trusted / "trpo.npz").read_bytes())
    data[100:164] = b"\x00" * 64
    (trusted / "trpo.npz").write_bytes(bytes(data))
    relist(manifest)
    unlisted = tmp_path / "copy"
    unlisted.mkdir()
    export_copy(unlisted, "ppo")
    start(graph, "sim_node", marker_rate=0.0)
    start(graph, "policy_controller", trusted_manifest=str(manifest))
    with GraphClient() as client:
        commands = client.collect(CableForces, "cdpr/cable_forces", QoSProfile(depth=1000))
        wait_until(lambda: len(commands) > 3, 60, "first commands", graph)
        assert commands[-1][1].controller == "trpo"
        cases = [(str(evil), "SB3 zip unpickles code"),
                 (str(unlisted / "ppo.policy.json"), "is not listed in"),
                 (str(trusted / "trpo.policy.json"), "cannot read weights")]
        for value, reason in cases:
            (ok, why), = client.set_parameters("policy_controller", {"policy": value})
            assert not ok and reason in why, why
            assert client.get_parameters("policy_controller", ["policy"]) == ["trpo"]
        assert not marker.exists()
        assert client.set_parameters("policy_controller", {"policy": "ppo"}) == [(True, "")]
        assert client.get_parameters("policy_controller", ["policy"]) == ["ppo"]
        n = len(commands)
        wait_until(lambda: any(m.controller == "ppo" for _, m in commands[n:]), 30,
                   "commands from ppo", graph)
        graph.check_running()
