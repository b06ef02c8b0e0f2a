"""Shipped policies: manifest checks, the exact fast inference path, refusal of bad files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from _bars import TIMED_TRACKING_M, WAYPOINT_REACHED_RMS_M

from cdpr_ros.evaluation.policy_metrics import metrics_of, policy_runs
from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import policies_dir
from cdpr_ros.policy.controller import FastPolicy, config_from_entry, load_policy
from cdpr_ros.policy.factory import policy_from_name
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
    controller = policy_from_name(ROBOT, name)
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


# ---------------------------------------------------- reproduced metrics, and bars of the problem
REPRODUCE_ABS_M = 1e-9
"""The evaluation is deterministic (fixed start, no noise, the numpy inference path): on the
pinned versions it gives the manifest's metrics to float rounding (0 apart, measured), so any
change of the policy, the plant or the protocols moves them past this until ``cdpr-eval
metrics`` rewrites the manifest."""
WORKING: dict[str, tuple[str, ...]] = {
    # the protocols in which README.md's results present each policy as working, where it is
    # held to the bars of tests/_bars.py (waypoint: every circle waypoint reached, each RMS at
    # most WAYPOINT_REACHED_RMS_M; timed: the circle within TIMED_TRACKING_M); in the others
    # it is held to its reproduced metrics only
    "trpo": ("waypoint",), "ppo": ("waypoint",), "ppo_discrete": ("waypoint",),  # lag 6 cm timed
    "td3": ("waypoint",), "ddpg": ("waypoint",),  # "do not use them for timed trajectories"
    "trpo_track": ("waypoint", "timed"), "ppo_track": ("waypoint", "timed"),
    "ppo_residual": ("waypoint", "timed"),
    "ppo_track_slow": (),  # the dt = 0.3 s policy of the sweep, "not meant for 10 Hz"
}


def reproduction_failures(measured: dict[str, float], shipped: dict[str, float]) -> list[str]:
    """The metrics that the evaluation does not reproduce to REPRODUCE_ABS_M."""
    if measured.keys() != shipped.keys():
        return [f"metrics {sorted(measured)} measured, {sorted(shipped)} shipped"]
    return [f"{key}: measured {measured[key]!r} m, manifest {shipped[key]!r} m"
            for key in shipped if abs(measured[key] - shipped[key]) > REPRODUCE_ABS_M]


def bar_failures(protocols: tuple[str, ...], runs: dict[str, dict]) -> list[str]:
    """The bars (tests/_bars.py) that the rows of :func:`policy_runs` miss in ``protocols``."""
    failures = []
    if "waypoint" in protocols:
        circle = runs["waypoint_circle_rms_m"]
        if circle["reached"] != circle["waypoints"]:
            failures.append(f"circle: {circle['reached']} of {circle['waypoints']} reached")
        failures += [f"{key} {row['rms_m'] * 1e3:.2f} mm > {WAYPOINT_REACHED_RMS_M * 1e3:.1f} mm"
                     for key, row in runs.items()
                     if key.startswith("waypoint_") and row["rms_m"] > WAYPOINT_REACHED_RMS_M]
    timed = runs["timed_circle_rms_m"]["rms_m"]
    if "timed" in protocols and timed > TIMED_TRACKING_M:
        failures.append(f"timed circle {timed * 1e3:.2f} mm > {TIMED_TRACKING_M * 1e3:g} mm")
    return failures


def test_every_shipped_policy_is_classified():
    assert sorted(WORKING) == SHIPPED


@pytest.fixture(scope="module")
def measured_runs() -> dict[str, dict[str, dict]]:
    return {name: policy_runs(name) for name in SHIPPED}


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_reproduces_its_metrics_and_meets_its_bars(name, measured_runs):
    """All four manifest metrics (waypoint circle / spirals, timed circle) reproduced, and the
    bars of the protocols the README presents the policy as working in (none: reproduced
    only, so a regression there fails the reproduction until the manifest is rewritten)."""
    runs = measured_runs[name]
    shipped = read_manifest()["policies"][name]["metrics"]
    assert not (failed := reproduction_failures(metrics_of(runs), shipped)), failed
    assert not (failed := bar_failures(WORKING[name], runs)), failed


def test_a_drifted_metric_or_a_missed_bar_is_caught(measured_runs):
    """The checks above can fail: a manifest metric 2e-9 m off, and a working policy's rows
    just past each bar."""
    shipped = read_manifest()["policies"]["trpo"]["metrics"]
    drifted = {**shipped, "waypoint_spiral2_rms_m": shipped["waypoint_spiral2_rms_m"] + 2e-9}
    assert reproduction_failures(metrics_of(measured_runs["trpo"]), drifted) == [
        f"waypoint_spiral2_rms_m: measured {shipped['waypoint_spiral2_rms_m']!r} m, manifest "
        f"{drifted['waypoint_spiral2_rms_m']!r} m"]
    runs = measured_runs["ppo_track"]
    both = ("waypoint", "timed")
    assert bar_failures(both, runs) == []

    def planted(key: str, **row: float) -> list[str]:
        return bar_failures(both, {**runs, key: {**runs[key], **row}})

    assert planted("timed_circle_rms_m", rms_m=0.0051) == ["timed circle 5.10 mm > 5 mm"]
    assert planted("waypoint_spiral1_rms_m", rms_m=0.0174) == [
        "waypoint_spiral1_rms_m 17.40 mm > 17.3 mm"]
    assert planted("waypoint_circle_rms_m", reached=18) == ["circle: 18 of 19 reached"]
    assert bar_failures(("waypoint",), {**runs, "timed_circle_rms_m": {"rms_m": 3.4}}) == []
