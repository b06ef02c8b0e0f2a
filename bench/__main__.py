"""``python -m bench``: controller compute per command (each fast path against the path it
replaced), policy inference (SB3 predict, the numpy export, onnxruntime on the ONNX export),
environment throughput and the servo round trip (``bench.servo_round_trip``) on this machine;
writes ``results/bench.json`` and ``results/bench.md``.

Prints medians over repeats and the ratios between the variants measured in this same run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from bench.mujoco_env import MUJOCO_MODELS, MUJOCO_SIZES, bench_mujoco_env, rows_markdown
from bench.targets import FINE_4096, TARGETS
from cdpr_ros import progress
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, write_results


def median_time(fn: Callable[[], object], number: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the mean time of one call (s)."""
    samples = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - start) / number)
    return statistics.median(samples)


def bench_policy(name: str, repeat: int) -> dict[str, Any]:
    from cdpr_ros.model.robot import load_robot
    from cdpr_ros.policy.controller import FastPolicy, config_from_entry, load_policy
    from cdpr_ros.policy.file_format import load_policy_file
    from cdpr_ros.rl.tasks import make_task

    model, entry = load_policy(name)
    fast = FastPolicy(model)
    obs = make_task(load_robot(), config_from_entry(entry), n=1, seed=0).reset()[0]
    onnx = load_policy_file(name, runtime="onnxruntime").network
    predict = median_time(lambda: model.predict(obs, deterministic=True), 200, repeat)
    numpy_path = median_time(lambda: fast(obs), 2000, repeat)
    onnx_path = median_time(lambda: onnx(obs), 2000, repeat)
    return {"policy": name, "predict_us": predict * 1e6, "fast_us": numpy_path * 1e6,
            "onnxruntime_us": onnx_path * 1e6, "speedup": predict / numpy_path,
            "onnxruntime_over_numpy": onnx_path / numpy_path}


def per_call_us(fn: Callable[[], object], calls: int) -> tuple[float, float]:
    """(p50, p99) of one call's time over ``calls`` calls, in us (timed one by one, so the
    p99 shows the stalls a control loop meets)."""
    times = np.empty(calls)
    for i in range(calls):
        start = time.perf_counter_ns()
        fn()
        times[i] = time.perf_counter_ns() - start
    return float(np.percentile(times, 50)) / 1e3, float(np.percentile(times, 99)) / 1e3


def bench_controllers(calls: int) -> list[dict[str, Any]]:
    """Controller compute per command (one state in, tensions out), each fast path against
    the path it replaced, measured here in the same run (#16's targets: PID <= 20 us, a
    policy <= 15 us, p50)."""
    from cdpr_ros.control.base import Setpoint, State
    from cdpr_ros.control.gains import load_gains, load_table
    from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
    from cdpr_ros.control.pid import PIDController
    from cdpr_ros.model import kinematics
    from cdpr_ros.model.robot import load_robot
    from cdpr_ros.policy.factory import policy_from_file

    robot = load_robot()
    rng = np.random.default_rng(0)
    box = robot.workspace
    cases = [(State(p, rng.normal(0.0, 0.2, 3)),
              Setpoint(p + rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.2, 3),
                       rng.normal(0.0, 0.5, 3)))
             for p in rng.uniform(box.low + 0.2, box.high - 0.2, (64, 3))]
    it = iter(range(10**12))

    def case() -> tuple[State, Setpoint]:
        return cases[next(it) % len(cases)]

    rows = []

    def row(name: str, what: str, fn: Callable[[], object],
            before: Callable[[], object] | None, target: float | None) -> None:
        p50, p99 = per_call_us(fn, calls)
        entry: dict[str, Any] = {"controller": name, "path": what, "p50_us": p50,
                                 "p99_us": p99, "target_p50_us": target}
        if before is not None:
            b50, b99 = per_call_us(before, calls)
            entry.update(before_p50_us=b50, before_p99_us=b99, speedup_p50=b50 / p50)
        rows.append(entry)
        progress.advance(doing=f"{name}: {what}")

    pid = load_gains(None, 0.01)
    fast, slow = PIDController(robot, pid), PIDController(robot, pid)

    def numpy_pid() -> object:  # the numpy path: pseudo-inverse and SVD of the tension line
        saved, kinematics.distribute_point4 = kinematics.distribute_point4, _no_point_path
        try:
            return slow._compute(*case(), 0.01)
        finally:
            kinematics.distribute_point4 = saved

    row("pid", "plain floats (four cables)", lambda: fast.compute(*case(), 0.01), numpy_pid,
        TARGETS["pid_p50"].bound)
    model_based = ModelBasedController(robot, load_table(ModelBasedGains, None, 0.1))
    row("model_based", "numpy, the tension line in plain floats",
        lambda: model_based.compute(*case(), 0.1), None, None)
    for name in POLICY_ROWS:
        controller = policy_from_file(robot, name)
        residual = controller.config.base != "none"
        row(name, "residual on model_based" if residual else "kept buffers, plain floats",
            partial(_policy_compute, controller, case),
            None if residual else partial(_policy_numpy, controller, case),
            None if residual else TARGETS[f"{name}_p50"].bound)
        obs = controller.observation(*case(), 0.1)
        row(f"{name} network", "its network alone", partial(controller.fast.single, obs),
            partial(controller.fast, obs), None)
    return rows


def _policy_compute(controller: Any, case: Callable[[], Any]) -> object:
    return controller.compute(*case(), 0.1)


def _policy_numpy(controller: Any, case: Callable[[], Any]) -> object:
    """A policy's command the numpy way: build_observation, the network, actions_to_tensions."""
    from cdpr_ros.rl.task import actions_to_tensions

    robot = controller.robot
    state, setpoint = case()
    action = controller.fast(controller.observation(state, setpoint, 0.1))
    return np.clip(actions_to_tensions(robot, controller.config, action), robot.tension_min,
                   robot.tension_max)


def _no_point_path(*_: object, **__: object) -> None:
    return None  # kinematics.distribute_point4 "not applicable": the numpy path runs


ENV_SIZES = (1, 64, 512, 4096)
MUJOCO_RATES = 2 * len(MUJOCO_MODELS) * len(MUJOCO_SIZES)  # rollout and loop per row
MUJOCO_NOTE = (" The MuJoCo plant (100 RK4 steps of 1 ms per env-step; the point-mass model and "
               "the 10 cm box tied at its top corners): its robots in `mujoco.rollout` on one "
               "thread per core against the Python loop over robots it replaced (in the numpy "
               "integrator's column), N over the median env-step.")
POLICY_ROWS = ("trpo", "ppo_track", "ppo_residual")
"""The policies of the controller table (each: its command, then its network alone)."""


def bench_env(seconds: float) -> list[dict[str, Any]]:
    """Env-steps per second of the batched env (``CDPRVecEnv``, uniformly random actions,
    auto-reset) at each size in both point-mass plants; the fine plant also with the numpy
    integrator the compiled kernel replaced (``step_fine_numpy``), in the same run (#16:
    >= 500 k at 4096); then the MuJoCo plant's rows (:mod:`bench.mujoco_env`)."""
    from cdpr_ros.model import dynamics
    from cdpr_ros.rl.env import CDPRVecEnv
    from cdpr_ros.rl.task import TaskConfig

    def rate(n: int, mode: str) -> float:
        vec = CDPRVecEnv(n, config=TaskConfig().with_options(mode=mode), seed=0)
        vec.reset()
        rng = np.random.default_rng(0)
        actions = [rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32) for _ in range(8)]
        vec.step(actions[0])  # compiled on first use
        steps, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < seconds:
            vec.step(actions[steps % 8])
            steps += 1
        progress.advance(doing=f"{mode} plant, N = {n}")
        return n * steps / elapsed

    rows = []
    for mode in ("fine", "paper"):
        for n in ENV_SIZES:
            row: dict[str, Any] = {"plant": mode, "n": n, "steps_per_s": rate(n, mode)}
            if mode == "fine":
                saved, dynamics.step_fine = dynamics.step_fine, dynamics.step_fine_numpy
                try:
                    row["numpy_steps_per_s"] = rate(n, mode)
                finally:
                    dynamics.step_fine = saved
                row["speedup"] = row["steps_per_s"] / row["numpy_steps_per_s"]
            rows.append(row)
    return rows + bench_mujoco_env(seconds)


def env_markdown(rows: list[dict[str, Any]]) -> str:
    """results/bench.md's env table."""
    mujoco_rows = [r for r in rows if r["plant"] == "mujoco"]
    lines = ["Env-steps per second of the batched env (`CDPRVecEnv`, dt = 0.1 s, uniformly "
             "random actions, auto-reset): the fine plant (1 ms velocity-Verlet sub-steps, "
             "compiled) against its numpy integrator in the same run, and the paper plant "
             "(Euler at dt)." + (MUJOCO_NOTE if mujoco_rows else ""), "",
             "| plant | N | env-steps/s | numpy integrator | speed-up | target |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        if r["plant"] == "mujoco":
            continue
        numpy_rate = (f"{r['numpy_steps_per_s']:.0f} | x{r['speedup']:.1f}"
                      if "numpy_steps_per_s" in r else "– | –")
        target = (f">= {TARGETS['env_fine_4096'].bound:.0f}"
                  if {"plant": r["plant"], "n": r["n"]} == dict(FINE_4096) else "–")
        lines.append(f"| {r['plant']} | {r['n']} | {r['steps_per_s']:.0f} | {numpy_rate} | "
                     f"{target} |")
    return "\n".join(lines + rows_markdown(mujoco_rows)) + "\n"


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    import os
    import platform

    cpu = platform.processor()
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "system": platform.platform()}


def controllers_markdown(rows: list[dict[str, Any]], info: dict[str, Any]) -> str:
    """results/bench.md's controller table (the README quotes it)."""
    lines = [f"Controller compute per command, one state in, tensions out; {info['cpu']}, "
             f"{info['cores']} cores, Python {info['python']}, numpy {info['numpy']}.",
             "The numpy path: the same controller as numpy array code (pseudo-inverse and SVD "
             "for the tension line), measured in the same run.", "",
             "| controller | path | p50 (us) | p99 (us) | numpy path, p50 / p99 (us) "
             "| target p50 |", "|---|---|---|---|---|---|"]
    for r in rows:
        before = (f"{r['before_p50_us']:.1f} / {r['before_p99_us']:.1f} "
                  f"(x{r['speedup_p50']:.1f})" if "before_p50_us" in r else "–")
        target = f"<= {r['target_p50_us']:.0f} us" if r["target_p50_us"] else "–"
        lines.append(f"| `{r['controller']}` | {r['path']} | {r['p50_us']:.1f} | "
                     f"{r['p99_us']:.1f} | {before} | {target} |")
    return "\n".join(lines) + "\n"


def markdown_file(results: dict[str, Any]) -> str:
    """results/bench.md from its JSON."""
    return ("# `make bench` (python -m bench)\n\n"
            + controllers_markdown(results["controllers"], results["machine"]) + "\n"
            + env_markdown(results["env"]))


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--calls", type=int, default=20000,
                        help="calls timed one by one per controller (p50, p99)")
    parser.add_argument("--env-seconds", type=float, default=3.0,
                        help="s of stepping per env size and plant")
    parser.add_argument("--out", default="results/bench",
                        help="write <out>.json and <out>.md ('' for neither)")
    parser.add_argument("--no-round-trip", action="store_true",
                        help="skip the servo round trip (bench.servo_round_trip: node processes "
                             "over DDS, about a minute)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from cdpr_ros.rl.manifest import read_manifest

    info = machine()
    policies = sorted(read_manifest()["policies"])
    timings = 2 + 2 * len(POLICY_ROWS)  # each a row of bench_controllers
    stages = [  # weights: about the seconds each takes
        Stage("controller compute", timings, "timings", weight=timings * args.calls * 3e-5),
        Stage("policy inference", len(policies), "policies",
              weight=len(policies) * (3.0 + 0.2 * args.repeat)),
        Stage("env throughput", 3 * len(ENV_SIZES) + MUJOCO_RATES, "rates",
              weight=(3 * len(ENV_SIZES) + MUJOCO_RATES) * (args.env_seconds + 0.3))]
    with Progress("python -m bench", stages) as bar:
        with bar.stage("controller compute"):
            controllers = bench_controllers(args.calls)
        with bar.stage("policy inference"):
            inference = []
            for name in policies:
                inference.append(bench_policy(name, args.repeat))
                bar.advance(doing=name)
        with bar.stage("env throughput"):
            env_rates = bench_env(args.env_seconds)
    results: dict[str, Any] = {"machine": info, "controllers": controllers,
                               "policies": inference, "env": env_rates}
    print(controllers_markdown(results["controllers"], info))
    print(f"policy inference, one observation (median of {args.repeat}):")
    for r in results["policies"]:
        print(f"  {r['policy']:<15} SB3 predict {r['predict_us']:7.1f} us   "
              f"FastPolicy (numpy) {r['fast_us']:6.1f} us   x{r['speedup']:.1f}   "
              f"onnxruntime {r['onnxruntime_us']:6.1f} us")
    print(env_markdown(results["env"]))
    if args.out:
        write_results(Path(f"{args.out}.json"), results, markdown_file,
                      command_line("python -m bench", sys.argv[1:]))
        print(f"wrote {args.out}.json and {args.out}.md")
    if args.no_round_trip:
        return 0
    from bench import servo_round_trip

    print("servo round trip, emulated bus (`python -m bench.servo_round_trip` writes "
          "results/servo_round_trip.*):")
    return servo_round_trip.main(["--out", ""])


if __name__ == "__main__":
    raise SystemExit(main())
