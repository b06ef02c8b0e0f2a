"""Hyper-parameter search with Optuna (``cdpr-train tune``) around a training YAML.

A study samples the hyper-parameters of one algorithm (:data:`SEARCH_SPACES`, in the spirit of
RL-Zoo's samplers) with a seeded TPE sampler, trains each trial like ``cdpr-train`` does (the
base config's batched env, seed and schedule; main stage only) and scores it with
:data:`OBJECTIVE`: timed tracking of the circle at the config's control period in the fine
plant (:func:`cdpr_ros.evaluation.protocols.run_timed`), lower is better. The same score,
taken during training, feeds a median pruner. Trials run in parallel as workers: processes,
on one machine or several, that open the same study in the same storage (an SQLAlchemy URL or
an Optuna journal file). Each trial keeps its whole training config in its user attributes,
so the best one is written as a YAML that ``cdpr-train --config`` trains as it is.
"""

from __future__ import annotations

import copy
import json
import os
import re
import secrets
import socket
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import optuna
import yaml
from optuna.storages.journal import JournalFileBackend
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from cdpr_ros import progress
from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.policy.controller import FastPolicy, PolicyController
from cdpr_ros.reference.trajectories import DEFAULT_PERIODS, make_timed
from cdpr_ros.rl.training import (
    TrainSpec,
    make_env,
    make_model,
    task_config,
    tolerance_callback,
    wall_time_callback,
)

OBJECTIVE = "timed_circle_rms_m"
OBJECTIVE_TEXT = (f"timed-tracking RMS (m) of the circle ({DEFAULT_PERIODS['circle']:g} s "
                  "period, 2 s settle) at the config's dt in the fine plant; lower is better")
STUDY_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
NET_ARCHS: dict[str, list[int]] = {"tiny": [32, 32], "small": [64, 64], "medium": [128, 128],
                                   "large": [256, 256]}
JOURNAL_PREFIX = "journal:"
# what a worker sees when another one creates the same new database's tables at that moment
RDB_CREATE_RACES = ("already exists", "UNIQUE constraint failed", "Duplicate entry",
                    "duplicate key value", "database is locked")


class TuneError(ValueError):
    """Bad input to a study (config, storage, arguments): one line for the user."""


class NoCompletedTrialError(RuntimeError):
    """Every trial of the study so far was pruned or failed."""


def default_storage(study: str) -> str:
    return f"sqlite:///runs/optuna/{study}.db"


def display_url(url: str) -> str:
    """``url`` with its password, if any, masked (for messages and files)."""
    return re.sub(r"(://[^:/@]*:)[^@]*@", r"\1***@", url)


def _rollout_batch(trial: optuna.Trial, spec: TrainSpec) -> tuple[int, int]:
    """``n_steps`` and a minibatch size as a share of the ``n_steps * n_envs`` rollout: the
    batched env makes rollouts of hundreds of robots, so a fixed RL-Zoo batch size of 8..512
    would mean thousands of gradient steps per epoch."""
    n_steps = trial.suggest_categorical("n_steps", [8, 16, 32, 64, 128])
    minibatches = trial.suggest_categorical("n_minibatches", [1, 2, 4, 8, 16, 32, 64])
    return n_steps, max(2, n_steps * spec.n_envs // minibatches)


def _networks(trial: optuna.Trial, spec: TrainSpec, shared: bool) -> None:
    """Net sizes and activation; ``shared``: one list (TD3 / DDPG), else pi and vf."""
    arch = NET_ARCHS[trial.suggest_categorical("net_arch", list(NET_ARCHS))]
    spec.policy_kwargs["net_arch"] = list(arch) if shared else {"pi": list(arch),
                                                                "vf": list(arch)}
    spec.policy_kwargs["activation_fn"] = trial.suggest_categorical("activation_fn",
                                                                    ["tanh", "relu"])


def sample_ppo(trial: optuna.Trial, spec: TrainSpec) -> None:
    spec.lr0 = trial.suggest_float("lr0", 1e-5, 3e-3, log=True)
    n_steps, batch_size = _rollout_batch(trial, spec)
    spec.hyperparams.update(
        n_steps=n_steps,
        batch_size=batch_size,
        n_epochs=trial.suggest_categorical("n_epochs", [3, 5, 10, 20]),
        gamma=trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99, 0.995, 0.999]),
        gae_lambda=trial.suggest_categorical("gae_lambda",
                                             [0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0]),
        ent_coef=trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        clip_range=trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.4]),
        max_grad_norm=trial.suggest_categorical("max_grad_norm", [0.3, 0.5, 1.0, 5.0, 100.0]),
    )
    _networks(trial, spec, shared=False)


def sample_trpo(trial: optuna.Trial, spec: TrainSpec) -> None:
    spec.lr0 = trial.suggest_float("lr0", 1e-5, 3e-3, log=True)  # the critic's
    n_steps, batch_size = _rollout_batch(trial, spec)
    spec.hyperparams.update(
        n_steps=n_steps,
        batch_size=batch_size,
        gamma=trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99, 0.995, 0.999]),
        gae_lambda=trial.suggest_categorical("gae_lambda",
                                             [0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0]),
        target_kl=trial.suggest_categorical("target_kl", [0.1, 0.05, 0.03, 0.02, 0.01, 0.005]),
        cg_max_steps=trial.suggest_categorical("cg_max_steps", [5, 10, 15, 20, 25]),
        n_critic_updates=trial.suggest_categorical("n_critic_updates", [5, 10, 20, 25]),
    )
    _networks(trial, spec, shared=False)


def sample_td3(trial: optuna.Trial, spec: TrainSpec) -> None:
    """TD3 and DDPG: one env step is ``n_envs`` transitions, so gradient steps per env step
    are searched rather than RL-Zoo's train_freq."""
    spec.lr0 = trial.suggest_float("lr0", 1e-5, 3e-3, log=True)
    spec.hyperparams.update(
        gamma=trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99, 0.995, 0.999]),
        batch_size=trial.suggest_categorical("batch_size", [64, 128, 256, 512, 1024]),
        tau=trial.suggest_categorical("tau", [0.001, 0.005, 0.01, 0.02, 0.05]),
        gradient_steps=trial.suggest_categorical("gradient_steps", [1, 2, 4]),
    )
    spec.action_noise = {"sigma": trial.suggest_float("action_noise_sigma", 0.0, 0.5)}
    _networks(trial, spec, shared=True)


SEARCH_SPACES: dict[str, Callable[[optuna.Trial, TrainSpec], None]] = {
    "ppo": sample_ppo, "ppo_discrete": sample_ppo, "trpo": sample_trpo,
    "td3": sample_td3, "ddpg": sample_td3,
}


def suggest_spec(trial: optuna.Trial, base: TrainSpec) -> TrainSpec:
    """A copy of ``base`` with the values ``trial`` samples from its algorithm's space."""
    if base.algo not in SEARCH_SPACES:
        raise TuneError(f"no search space for algorithm {base.algo!r} "
                        f"(have {', '.join(SEARCH_SPACES)})")
    spec = copy.deepcopy(base)
    SEARCH_SPACES[base.algo](trial, spec)
    return spec


def spec_to_dict(spec: TrainSpec) -> dict[str, Any]:
    """``spec`` as plain data (what a training YAML holds), JSON round-tripped."""
    data: dict[str, Any] = json.loads(json.dumps(asdict(spec)))
    return data


def timed_circle_rms(model: BaseAlgorithm, spec: TrainSpec, robot: RobotDescription) -> float:
    """:data:`OBJECTIVE` of ``model``, run as ``cdpr-eval`` runs a shipped policy."""
    config = task_config(spec)
    controller = PolicyController(robot, FastPolicy(model), config, name=spec.name)
    return run_timed(controller, robot, make_timed("circle"), config.dt, "fine").rms


class TrialEvalCallback(BaseCallback):
    """Score the model when training passes each of ``steps``, report it to the trial and
    stop training if the pruner says so."""

    def __init__(self, trial: optuna.Trial, steps: list[int],
                 score: Callable[[BaseAlgorithm], float]) -> None:
        super().__init__()
        self.trial = trial
        self.steps = steps
        self.score = score
        self.pruned = False
        self._next = 0

    def _on_step(self) -> bool:
        progress.update(completed=self.num_timesteps)
        if self._next < len(self.steps) and self.num_timesteps >= self.steps[self._next]:
            self.trial.report(self.score(self.model), self.steps[self._next])
            self._next += 1
            if self.trial.should_prune():
                self.pruned = True
                return False
        return True


def trial_stage(run: int) -> str:
    """The progress stage of this worker's ``run``-th trial (1, 2, ...)."""
    return f"trial {run}"


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def make_objective(base: TrainSpec, timesteps: int, evaluations: int, log_dir: Path,
                   threads: int = 1, sampler_seed: int | None = None,
                   ) -> Callable[[optuna.Trial], float]:
    """The study's objective: train one sampled config for ``timesteps``, scored
    ``evaluations`` times (the last one, at the end, is the trial's value)."""
    import torch

    robot = load_robot(base.robot)
    checks = [timesteps * k // evaluations for k in range(1, evaluations)]
    runs = iter(range(1, 2**31))

    def objective(trial: optuna.Trial) -> float:
        with progress.stage(trial_stage(next(runs))):
            progress.update(doing=f"trial {trial.number} of the study")
            return run_trial(trial)

    def run_trial(trial: optuna.Trial) -> float:
        torch.set_num_threads(threads)
        spec = suggest_spec(trial, base)
        trial.set_user_attr("worker", worker_id())
        trial.set_user_attr("hostname", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        trial.set_user_attr("sampler_seed", sampler_seed)
        trial.set_user_attr("config", spec_to_dict(spec))
        trial_dir = log_dir / f"trial_{trial.number}"
        trial_dir.mkdir(parents=True, exist_ok=True)

        def score(model: BaseAlgorithm) -> float:
            return timed_circle_rms(model, spec, robot)

        env = make_env(spec, robot, task_config(spec), spec.seed, trial_dir / "monitor")
        model = make_model(spec, env, spec.lr0)
        evaluate = TrialEvalCallback(trial, checks, score)
        t0 = time.monotonic()
        model.learn(timesteps, callback=CallbackList([
            wall_time_callback(spec.wall_time_limit_s),
            tolerance_callback(spec.tolerance_curriculum, timesteps), evaluate]))
        trial.set_user_attr("steps", int(model.num_timesteps))
        progress.update(completed=model.num_timesteps, total=model.num_timesteps)  # whole rollouts
        trial.set_user_attr("wall_time_s", round(time.monotonic() - t0, 1))
        if evaluate.pruned:
            progress.note(f"trial {trial.number} pruned")
            raise optuna.TrialPruned(f"pruned at {model.num_timesteps} steps")
        value = score(model)
        trial.report(value, timesteps)
        progress.note(f"trial {trial.number}: {OBJECTIVE} = {value:.6g}")
        return value

    return objective


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def open_storage(url: str) -> optuna.storages.BaseStorage:
    """An SQLAlchemy URL (``sqlite:///...``, ``postgresql://...``, ``mysql+pymysql://...``) or
    ``journal:PATH`` (Optuna's journal file, for a shared disk without a database)."""
    if url.startswith(JOURNAL_PREFIX):
        path = url[len(JOURNAL_PREFIX):]
        if not path:
            raise TuneError(f"storage {display_url(url)!r}: journal needs a file, journal:PATH")
        try:
            return optuna.storages.JournalStorage(JournalFileBackend(path))
        except OSError as exc:
            raise TuneError(f"cannot open storage {display_url(url)!r}: {exc}") from exc
    for attempt in range(5):
        try:
            return optuna.storages.RDBStorage(url)
        except Exception as exc:  # SQLAlchemy and its drivers raise many kinds
            text = _first_line(exc)
            cause = None if exc.__cause__ is None else _first_line(exc.__cause__)
            if cause and cause not in text:  # e.g. Optuna's "Failed to import DB access module"
                text = f"{text} ({cause})"
            # workers creating the same new database's tables at once: the later ones retry
            if attempt < 4 and any(race in text for race in RDB_CREATE_RACES):
                time.sleep(0.5 + attempt)
                continue
            raise TuneError(f"cannot open storage {display_url(url)!r}: {text}") from exc
    raise AssertionError("unreachable")


def open_study(name: str, storage_url: str, base: TrainSpec, timesteps: int,
               seed: int | None) -> optuna.Study:
    """Create or join study ``name``; a study made from another base config or budget is
    refused (its trials would not be comparable)."""
    if not STUDY_NAME.fullmatch(name):
        raise TuneError(f"study name {name!r}: use letters, digits, '_', '.', '-'")
    storage = open_storage(storage_url)
    warmup = timesteps // 3  # the first scores are noisy: never pruned on them
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # "created" / "using": said by the CLI
    try:
        study = optuna.create_study(
            storage=storage, study_name=name, direction="minimize", load_if_exists=True,
            sampler=optuna.samplers.TPESampler(seed=seed),
            pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=warmup))
    finally:
        optuna.logging.set_verbosity(verbosity)
    where = display_url(storage_url)
    if study.direction != optuna.study.StudyDirection.MINIMIZE:
        raise TuneError(f"study {name!r} in {where} maximizes; {OBJECTIVE} is minimized")
    want: dict[str, Any] = {"objective": OBJECTIVE, "timesteps": timesteps,
                            "base": spec_to_dict(base),
                            "objective_text": OBJECTIVE_TEXT}
    have = study.user_attrs
    for key, value in want.items():
        if key not in have:
            study.set_user_attr(key, value)
        elif have[key] != value:
            if key == "base":
                differ = sorted(k for k in value if have[key].get(k) != value[k])
                what = f"base config (it differs in {', '.join(differ)})"
            else:
                what = f"{key} ({json.dumps(have[key])})"
            raise TuneError(f"study {name!r} in {where} was made with another {what}; "
                            "use another study name")
    return study


@dataclass
class TuneResult:
    study: optuna.Study
    best: optuna.trial.FrozenTrial
    best_yaml: Path
    states: dict[str, int]


def write_best_yaml(study: optuna.Study, trial: optuna.trial.FrozenTrial, path: Path,
                    storage_url: str) -> Path:
    """The training config of ``trial`` as a YAML for ``cdpr-train --config``."""
    config = trial.user_attrs["config"]
    TrainSpec(**copy.deepcopy(config))  # refuse to write what cdpr-train could not read
    header = [
        f"# Best trial {trial.number} of Optuna study {study.study_name!r} "
        f"({display_url(storage_url)}), run by {trial.user_attrs.get('worker', '?')}:",
        f"# {OBJECTIVE} = {trial.value:.6g}, the {OBJECTIVE_TEXT}.",
        f"# Trained for {config['total_timesteps']} steps, main stage only.",
        f"# Sampled: {json.dumps(trial.params)}",
        f"# Train it: cdpr-train --config {path}",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("\n".join(header) + "\n" + yaml.safe_dump(config, sort_keys=False))
    tmp.replace(path)
    return path


def tune(config: Path, study_name: str, storage: str | None = None, trials: int = 10,
         timesteps: int | None = None, seed: int | None = None, evaluations: int = 4,
         log_dir: Path | None = None, threads: int = 1,
         announce: Callable[[optuna.Study, str, int], None] | None = None) -> TuneResult:
    """Run ``trials`` trials of study ``study_name`` in this process (one worker), then
    write the study's best trial (all workers') to ``<log_dir>/best.yaml``. ``announce`` is
    called with the opened study, its storage URL and the sampler's seed (``seed``, or
    drawn at random) before the first trial."""
    if not STUDY_NAME.fullmatch(study_name):
        raise TuneError(f"study name {study_name!r}: use letters, digits, '_', '.', '-'")
    if trials < 1:
        raise TuneError(f"--trials must be at least 1, got {trials}")
    if evaluations < 1:
        raise TuneError(f"--evaluations must be at least 1, got {evaluations}")
    if not config.is_file():
        raise TuneError(f"no training config {config}")
    try:
        base = TrainSpec.from_yaml(config)
    except (TypeError, ValueError, yaml.YAMLError) as exc:
        raise TuneError(f"{config}: {str(exc).splitlines()[0]}") from exc
    if base.algo not in SEARCH_SPACES:
        raise TuneError(f"{config}: no search space for algorithm {base.algo!r}")
    steps = base.total_timesteps if timesteps is None else timesteps
    if steps < 1:
        raise TuneError(f"--timesteps must be at least 1, got {steps}")
    base.finetune = None  # trials train the main stage; the best YAML is what a trial trained
    base.total_timesteps = steps
    base.name = f"{base.name}_{study_name}"
    url = storage or default_storage(study_name)
    if storage is None:
        Path("runs", "optuna").mkdir(parents=True, exist_ok=True)
    seed = secrets.randbelow(2**31) if seed is None else seed
    study = open_study(study_name, url, base, steps, seed)
    if announce is not None:
        announce(study, url, seed)
    log_dir = Path("runs") / "optuna" / study_name if log_dir is None else log_dir
    objective = make_objective(base, steps, evaluations, log_dir, threads, seed)
    verbosity = optuna.logging.get_verbosity()
    if progress.is_open():  # a line per trial from the progress, not from Optuna too
        optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # a sampled config that SB3 refuses, or a run whose losses diverge, fails its trial
        # and the worker goes on
        try:
            study.optimize(objective, n_trials=trials, catch=(ValueError, AssertionError),
                           gc_after_trial=True)
        finally:
            optuna.logging.set_verbosity(verbosity)
    states: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        states[t.state.name] = states.get(t.state.name, 0) + 1
    try:
        best = study.best_trial
    except ValueError as exc:
        raise NoCompletedTrialError(f"study {study_name!r} has no completed trial yet "
                                    f"({states})") from exc
    path = write_best_yaml(study, best, log_dir / "best.yaml", url)
    return TuneResult(study, best, path, states)
