"""``cdpr-train tune`` (cdpr_ros.evaluation.hpo): workers sharing a study, pruning, the best
trial's YAML, the search spaces and the error lines. Tiny budgets: 4 robots, 256 steps."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml

from cdpr_ros.cli.train import main
from cdpr_ros.evaluation.hpo import (
    NET_ARCHS,
    OBJECTIVE,
    SEARCH_SPACES,
    TuneError,
    make_objective,
    open_study,
    spec_to_dict,
    suggest_spec,
)
from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import config_dir
from cdpr_ros.policy.factory import policy_from_name
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.rl.algorithms import ALGORITHMS
from cdpr_ros.rl.schedules import cosine_warmup
from cdpr_ros.rl.training import TrainSpec, make_model

BASE = {"ppo": "ppo_track", "ppo_discrete": "ppo_discrete", "trpo": "trpo_track",
        "td3": "td3", "ddpg": "ddpg"}
TIMEOUT_S = 400  # two workers on a loaded 2-core machine; typically well under a minute


def _cli() -> list[str]:
    script = Path(sys.executable).with_name("cdpr-train")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "cdpr_ros.cli.train"]


def _tiny_config(tmp_path: Path, name: str = "ppo_track", **changes: object) -> Path:
    data = yaml.safe_load((config_dir() / "train" / f"{name}.yaml").read_text())
    data.update(n_envs=4, total_timesteps=256, wall_time_limit_s=300, **changes)
    path = tmp_path / f"tiny_{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _workers(tmp_path: Path, config: Path, study: str, trials: int,
             storage: list[str]) -> list[tuple[subprocess.Popen[str], Path]]:
    procs = []
    for seed in (1, 2):
        log = tmp_path / f"worker_{study}_{seed}.log"
        with log.open("w") as fh:
            procs.append((subprocess.Popen(
                [*_cli(), "tune", "--config", str(config), "--study", study, *storage,
                 "--trials", str(trials), "--timesteps", "256", "--evaluations", "2",
                 "--seed", str(seed)],
                cwd=tmp_path, stdout=fh, stderr=subprocess.STDOUT, text=True), log))
    for proc, log in procs:
        assert proc.wait(timeout=TIMEOUT_S) == 0, log.read_text()[-4000:]
    return procs


def _check_shared(study: optuna.Study, procs: list[tuple[subprocess.Popen[str], Path]],
                  trials: int) -> list[optuna.trial.FrozenTrial]:
    assert len(study.trials) == 2 * trials
    workers = {f"{socket.gethostname()}:{proc.pid}" for proc, _ in procs}
    by_worker = {t.user_attrs["worker"] for t in study.trials}
    assert by_worker == workers  # both contributed, each recorded as host:pid
    assert ({(t.user_attrs["pid"], t.user_attrs["sampler_seed"]) for t in study.trials}
            == {(proc.pid, seed) for (proc, _), seed in zip(procs, (1, 2), strict=True)})
    assert study.user_attrs["objective"] == OBJECTIVE
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert done
    for t in study.trials:
        # one score reported during training (128 steps: the pruner's), one at the end
        assert 128 in t.intermediate_values, t
    for t in done:
        assert sorted(t.intermediate_values) == [128, 256]
        assert t.value == t.intermediate_values[256] and t.value > 0
    return done


def test_two_workers_share_a_sqlite_study_and_the_best_yaml_trains(tmp_path):
    config = _tiny_config(tmp_path)
    procs = _workers(tmp_path, config, "pair", 2, [])  # default storage: runs/optuna/pair.db
    assert (tmp_path / "runs" / "optuna" / "pair.db").is_file()
    study = optuna.load_study(study_name="pair",
                              storage=f"sqlite:///{tmp_path}/runs/optuna/pair.db")
    _check_shared(study, procs, 2)
    best = study.best_trial
    assert "best trial" in procs[-1][1].read_text()

    best_yaml = tmp_path / "runs" / "optuna" / "pair" / "best.yaml"
    spec = TrainSpec.from_yaml(best_yaml)
    assert spec_to_dict(spec) == best.user_attrs["config"]
    assert spec.total_timesteps == 256 and spec.finetune is None and spec.name == "ppo_track_pair"
    # the sampled values are the ones the YAML trains with
    assert spec.lr0 == best.params["lr0"]
    assert spec.hyperparams["n_steps"] == best.params["n_steps"]
    assert spec.policy_kwargs["net_arch"]["pi"] == NET_ARCHS[best.params["net_arch"]]

    out = subprocess.run([*_cli(), "--config", str(best_yaml), "--out", str(tmp_path / "pol"),
                          "--log-dir", str(tmp_path / "log"), "--no-progress"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert out.returncode == 0, out.stderr[-4000:]
    robot = load_robot()
    controller = policy_from_name(robot, "ppo_track_pair", tmp_path / "pol")
    rms = run_timed(controller, robot, make_timed("circle"), spec.env["dt"], "fine").rms
    # same config and seed: cdpr-train reproduces the best trial's policy and its score
    assert rms == pytest.approx(best.value, rel=1e-6)


def test_two_workers_share_a_journal_file_study(tmp_path):
    config = _tiny_config(tmp_path)
    journal = tmp_path / "shared" / "study.log"
    journal.parent.mkdir()
    procs = _workers(tmp_path, config, "journal", 1, ["--storage", f"journal:{journal}"])
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal)))
    _check_shared(optuna.load_study(study_name="journal", storage=storage), procs, 1)


def test_pruned_trial_stops_training_at_its_report(tmp_path):
    base = TrainSpec.from_yaml(_tiny_config(tmp_path))
    base.total_timesteps = 1024
    # any RMS is above 1e-9 m: the first report prunes
    study = optuna.create_study(direction="minimize",
                                sampler=optuna.samplers.RandomSampler(seed=0),
                                pruner=optuna.pruners.ThresholdPruner(upper=1e-9))
    study.optimize(make_objective(base, 1024, 4, tmp_path), n_trials=1)
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert list(trial.intermediate_values) == [256]
    assert trial.user_attrs["steps"] < 1024  # training stopped there


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_sampled_values_reach_the_model(tmp_path, algo):
    from cdpr_ros.rl.env import CDPRVecEnv
    from cdpr_ros.rl.training import task_config

    assert algo in SEARCH_SPACES
    base = TrainSpec.from_yaml(config_dir() / "train" / f"{BASE[algo]}.yaml")
    base.n_envs = 4
    if "buffer_size" in base.hyperparams:
        base.hyperparams["buffer_size"] = 1000
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    for _ in range(3):
        trial = study.ask()
        spec = suggest_spec(trial, base)
        p = trial.params
        path = tmp_path / "trial.yaml"
        path.write_text(yaml.safe_dump(spec_to_dict(spec)))
        spec = TrainSpec.from_yaml(path)  # what cdpr-train reads
        model = make_model(spec, CDPRVecEnv(4, load_robot(), task_config(spec), seed=0),
                           spec.lr0)
        assert model.lr_schedule(0.5) == pytest.approx(cosine_warmup(p["lr0"])(0.5))
        assert model.gamma == p["gamma"]
        width = NET_ARCHS[p["net_arch"]]
        activation = {"tanh": "Tanh", "relu": "ReLU"}[p["activation_fn"]]
        if algo in ("td3", "ddpg"):
            layers = list(model.policy.actor.mu)
            assert model.batch_size == p["batch_size"] and model.tau == p["tau"]
            assert model.gradient_steps == p["gradient_steps"]
            assert model.action_noise._sigma[0] == pytest.approx(p["action_noise_sigma"])
        else:
            layers = list(model.policy.mlp_extractor.policy_net)
            assert model.n_steps == p["n_steps"] and model.gae_lambda == p["gae_lambda"]
            assert model.batch_size == max(2, p["n_steps"] * 4 // p["n_minibatches"])
            if algo == "trpo":
                assert model.target_kl == p["target_kl"]
                assert model.cg_max_steps == p["cg_max_steps"]
                assert model.n_critic_updates == p["n_critic_updates"]
            else:
                assert model.n_epochs == p["n_epochs"] and model.ent_coef == p["ent_coef"]
                assert model.clip_range(1.0) == p["clip_range"]
                assert model.max_grad_norm == p["max_grad_norm"]
        widths = [m.out_features for m in layers if type(m).__name__ == "Linear"]
        assert widths[:len(width)] == width
        assert type(layers[1]).__name__ == activation
        study.tell(trial, 1.0)
    # values not searched stay the base's
    assert spec.env == base.env and spec.seed == base.seed and spec.n_envs == 4


def _one_error_line(capsys, argv: list[str], *words: str, rc: int = 2) -> str:
    assert main(["tune", *argv]) == rc
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cdpr-train tune: "), captured.err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def test_bad_input_gets_one_clear_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    good = _tiny_config(tmp_path)
    unknown = _tiny_config(tmp_path, "ppo", algo="a2c")
    args = ["--study", "s"]
    _one_error_line(capsys, ["--config", str(unknown), *args], "unknown algorithm 'a2c'")
    _one_error_line(capsys, ["--config", str(tmp_path / "none.yaml"), *args], "none.yaml")
    _one_error_line(capsys, ["--config", str(good), *args, "--trials", "0"], "--trials")
    _one_error_line(capsys, ["--config", str(good), *args, "--timesteps", "0"], "--timesteps")
    _one_error_line(capsys, ["--config", str(good), "--study", "a/b"], "study name")
    for storage in (f"sqlite:///{tmp_path}/no/such/dir/s.db", "nosuchdb://host/s",
                    f"journal:{tmp_path}/no/such/dir/s.log", "journal:",
                    "postgresql://user:secret@127.0.0.1:1/db"):
        line = _one_error_line(capsys, ["--config", str(good), *args, "--storage", storage],
                               "storage")
        assert "secret" not in line
    assert not (tmp_path / "runs").exists()  # nothing trained, nothing written

    # a study made from another budget is not joined
    url = f"sqlite:///{tmp_path}/s.db"
    base = TrainSpec.from_yaml(good)
    base.finetune, base.name = None, f"{base.name}_s"
    open_study("s", url, base, 256, seed=0)
    with pytest.raises(TuneError, match="another timesteps"):
        open_study("s", url, base, 512, seed=0)
    other = TrainSpec.from_yaml(good)
    other.finetune, other.name, other.lr0 = None, f"{base.name}_s", 1e-4
    with pytest.raises(TuneError, match="another base config .it differs in lr0, name"):
        open_study("s", url, other, 256, seed=0)
    _one_error_line(capsys, ["--config", str(good), *args, "--storage", url, "--timesteps",
                             "512"], "another timesteps")
