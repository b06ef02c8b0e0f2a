"""``python -m bench``: policy inference (SB3 predict, the numpy export, onnxruntime on the
ONNX export), environment throughput and the servo round trip
(``bench.servo_round_trip``) on this machine.

Prints medians over repeats and the ratios between the variants measured in this same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np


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


def bench_env(repeat: int) -> dict[str, float]:
    from cdpr_ros.rl.env import CDPREnv, CDPRVecEnv

    env = CDPREnv()
    env.reset(seed=0)
    action = np.zeros(4, dtype=np.float32)

    def single() -> None:
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    out = {"single_steps_per_s": 1.0 / median_time(single, 500, repeat)}
    for n in (16, 512):
        vec = CDPRVecEnv(n, seed=0)
        vec.reset()
        actions = np.zeros((n, 4), dtype=np.float32)
        out[f"vec{n}_steps_per_s"] = n / median_time(partial(vec.step, actions), 20, repeat)
    paper = CDPREnv(mode="paper")
    paper.reset(seed=0)

    def paper_step() -> None:
        _, _, term, trunc, _ = paper.step(action)
        if term or trunc:
            paper.reset()

    out["paper_mode_single_steps_per_s"] = 1.0 / median_time(paper_step, 2000, repeat)
    out["vec512_over_single"] = out["vec512_steps_per_s"] / out["single_steps_per_s"]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--json", help="also write the figures here")
    parser.add_argument("--no-round-trip", action="store_true",
                        help="skip the servo round trip (bench.servo_round_trip: node processes "
                             "over DDS, about a minute)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from cdpr_ros.rl.manifest import read_manifest

    results: dict[str, Any] = {
        "policies": [bench_policy(n, args.repeat) for n in sorted(read_manifest()["policies"])],
        "env": bench_env(args.repeat)}
    print(f"policy inference, one observation (median of {args.repeat}):")
    for r in results["policies"]:
        print(f"  {r['policy']:<15} SB3 predict {r['predict_us']:7.1f} us   "
              f"FastPolicy (numpy) {r['fast_us']:6.1f} us   x{r['speedup']:.1f}   "
              f"onnxruntime {r['onnxruntime_us']:6.1f} us")
    env = results["env"]
    print("environment steps per second (dt = 0.1 s, fine physics, 1 ms sub-steps):")
    print(f"  single env {env['single_steps_per_s']:9.0f}   VecEnv(16) "
          f"{env['vec16_steps_per_s']:9.0f}   VecEnv(512) {env['vec512_steps_per_s']:9.0f}"
          f"   (x{env['vec512_over_single']:.0f} over single)")
    print(f"  paper mode (Euler at dt), single env {env['paper_mode_single_steps_per_s']:9.0f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    if args.no_round_trip:
        return 0
    from bench import servo_round_trip

    print("servo round trip, emulated bus (`python -m bench.servo_round_trip` writes "
          "results/servo_round_trip.*):")
    return servo_round_trip.main(["--out", ""])


if __name__ == "__main__":
    raise SystemExit(main())
