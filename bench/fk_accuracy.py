"""``python -m bench.fk_accuracy``: forward-kinematics accuracy and cost, and the state
estimator's velocity lag / noise, written to ``results/forward_kinematics.json``.

* accuracy over random feasible positions: noise-free (cold and warm starts), 1 mm Gaussian
  length noise, and 12-bit encoders on the 0.05 m drums (a length quantum of
  2 pi 0.05 / 4096 = 76.7 um, with a random calibration phase per cable);
* cost per call: this solver warm and cold, ``scipy.optimize.least_squares`` (the general
  solver, the baseline) from the same start, one estimator update;
* the velocity filter: its lag (constant acceleration from rest, exact lengths) and its error
  on the paper's circle (0.5 m, 10 s) read by 12-bit encoders, at 100 Hz and 500 Hz, for a
  sweep of ``acceleration_noise``; finite differences of the positions beside it; and the
  default fused with drive velocities quantised as a Dynamixel X reports them.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.estimation.state_estimator import EstimatorConfig, StateEstimator
from cdpr_ros.model.forward_kinematics import ForwardKinematics
from cdpr_ros.model.kinematics import cable_lengths, jacobian, sample_feasible
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.provenance import command_line, write_results


def scipy_forward_kinematics(anchors: np.ndarray, lengths: np.ndarray,
                             start: np.ndarray) -> np.ndarray:
    """The baseline: the general solver (scipy's trust-region least squares), same start."""
    from scipy.optimize import least_squares

    return least_squares(lambda p: cable_lengths(anchors, p) - lengths, start,
                         jac=lambda p: jacobian(anchors, p), xtol=1e-14, ftol=1e-14,
                         gtol=1e-14).x


RESULTS = Path(__file__).resolve().parents[1] / "results" / "forward_kinematics.json"
ENCODER_BITS = 12
ENCODER_QUANTUM = 2 * np.pi * 0.05 / 2**ENCODER_BITS  # m of cable per count, 0.05 m drum
RATE_QUANTUM = 0.229 * 2 * np.pi / 60 * 0.05  # m/s per unit: Dynamixel X, 0.229 rpm, 0.05 m drum
LENGTH_NOISE = 1e-3  # m, the Gaussian case
ACCELERATION_SWEEP = (0.01, 0.03, 0.1, 0.3, 1.0)  # m/s^1.5


def quantise(lengths: np.ndarray, quantum: float, phase: np.ndarray) -> np.ndarray:
    """Lengths read by an encoder of ``quantum`` m per count whose zero sits at ``phase``."""
    return quantum * np.round((lengths + phase) / quantum) - phase


def error_stats(errors: np.ndarray) -> dict[str, Any]:
    """RMS, median, 95th percentile and max of the position error norms (m), and per axis."""
    norm = np.linalg.norm(errors, axis=1)
    return {"rms_m": float(np.sqrt(np.mean(norm**2))), "p50_m": float(np.median(norm)),
            "p95_m": float(np.percentile(norm, 95)), "max_m": float(norm.max()),
            "rms_axis_m": np.sqrt(np.mean(errors**2, axis=0)).tolist()}


def accuracy(robot: RobotDescription, n: int, seed: int) -> dict[str, Any]:
    """Forward kinematics of ``n`` random feasible positions under each measurement case."""
    rng = np.random.default_rng(seed)
    positions = sample_feasible(robot, rng, n)
    exact = cable_lengths(robot.anchors, positions)
    m = robot.n_cables
    cases: dict[str, tuple[np.ndarray, bool]] = {
        "noise_free_cold": (exact, False),
        "noise_free_warm": (exact, True),
        "length_noise_1mm": (exact + rng.normal(0.0, LENGTH_NOISE, exact.shape), False),
        "encoder_12bit": (quantise(exact, ENCODER_QUANTUM, rng.uniform(0, ENCODER_QUANTUM, (n, m))),
                          False),
    }
    fk = ForwardKinematics(robot.anchors)
    out: dict[str, Any] = {}
    for name, (lengths, warm) in cases.items():
        errors, residuals, iterations, converged = [], [], [], 0
        for p, meas in zip(positions, lengths, strict=True):
            fk.reset()
            guess = p + rng.normal(0.0, 0.01, 3) if warm else None  # 1 cm: 1 m/s at 100 Hz
            sol = fk.solve(meas, guess)
            errors.append(sol.position - p)
            residuals.append(sol.residual_rms)
            iterations.append(sol.iterations)
            converged += sol.converged
        out[name] = {"points": n, **error_stats(np.array(errors)),
                     "residual_rms_mean_m": float(np.mean(residuals)),
                     "residual_rms_max_m": float(np.max(residuals)),
                     "iterations_mean": float(np.mean(iterations)),
                     "iterations_max": int(np.max(iterations)),
                     "converged_share": converged / n}
    return out


def median_us(fn: Callable[[], object], number: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the CPU time of one call (us): process time, so other
    load on the machine does not count."""
    samples = []
    for _ in range(repeat):
        start = time.process_time()
        for _ in range(number):
            fn()
        samples.append((time.process_time() - start) / number)
    return statistics.median(samples) * 1e6


def timing(robot: RobotDescription, repeat: int) -> dict[str, float]:
    """CPU cost of one call (us, median of ``repeat``) on this machine."""
    a = robot.anchors
    p = np.array([0.2, -0.1, 1.0])
    lengths = cable_lengths(a, p)
    start = p + 0.01
    fk = ForwardKinematics(a)

    def warm() -> None:
        fk.last = start
        fk.solve(lengths)

    def cold() -> None:
        fk.reset()
        fk.solve(lengths)

    est = StateEstimator(a)
    track = cable_lengths(a, circle(np.arange(1000) / 100.0)[0])  # the circle at 100 Hz
    step = [0]

    def update() -> None:
        step[0] += 1
        est.update(step[0] * 10_000_000, track[step[0] % len(track)])

    out = {"warm_us": median_us(warm, 2000, repeat), "cold_us": median_us(cold, 2000, repeat),
           "scipy_least_squares_us": median_us(lambda: scipy_forward_kinematics(a, lengths, start),
                                               100, repeat),
           "estimator_update_us": median_us(update, 2000, repeat)}  # FK warm + filter
    out["scipy_over_warm"] = out["scipy_least_squares_us"] / out["warm_us"]
    return out


def circle(t: np.ndarray, radius: float = 0.5, period: float = 10.0,
           z: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The paper's circle at constant speed: positions and velocities at times ``t``."""
    w = 2 * np.pi / period
    p = np.stack([radius * np.cos(w * t), radius * np.sin(w * t), np.full_like(t, z)], -1)
    v = np.stack([-radius * w * np.sin(w * t), radius * w * np.cos(w * t), np.zeros_like(t)], -1)
    return p, v


def circle_velocity_rms(robot: RobotDescription, config: EstimatorConfig | None, rate: float,
                        *, rates: bool = False, jitter: float = 0.0, seed: int = 0,
                        duration: float = 12.0, settle: float = 2.0) -> dict[str, float]:
    """Velocity and position RMS errors (m/s, m) of the estimator (``config``; None: finite
    differences of the forward-kinematics positions) on the circle read by 12-bit encoders at
    ``rate`` Hz, stamps jittered by ``jitter`` periods, the first ``settle`` s left out."""
    rng = np.random.default_rng(seed)
    steps = int(round(duration * rate))
    t = (np.arange(steps) + rng.uniform(-jitter, jitter, steps)) / rate
    p, v = circle(t)
    a = robot.anchors
    lengths = quantise(cable_lengths(a, p), ENCODER_QUANTUM,
                       rng.uniform(0, ENCODER_QUANTUM, robot.n_cables))
    length_rates = RATE_QUANTUM * np.round(np.einsum("tij,tj->ti", jacobian(a, p), v)
                                           / RATE_QUANTUM)
    if config is None:
        fk = ForwardKinematics(a)
        pos = np.array([fk.solve(x).position for x in lengths])
        vel = np.vstack([np.zeros(3), np.diff(pos, axis=0) / np.diff(t)[:, None]])
    else:
        est = StateEstimator(a, config)
        out = [est.update(int(round(s * 1e9)), x, r if rates else None)
               for s, x, r in zip(t, lengths, length_rates, strict=True)]
        pos = np.array([e.position for e in out])
        vel = np.array([e.velocity for e in out])
    keep = t >= settle
    return {"velocity_rms_m_s": float(np.sqrt(np.mean(np.sum((vel - v)[keep] ** 2, 1)))),
            "position_rms_m": float(np.sqrt(np.mean(np.sum((pos - p)[keep] ** 2, 1))))}


def lag_s(robot: RobotDescription, config: EstimatorConfig, rate: float,
          acceleration: float = 1.0, duration: float = 1.0) -> float:
    """The velocity lag (s): velocity error / acceleration after ``duration`` s of constant
    acceleration along x from rest, exact lengths, no rates."""
    t = np.arange(int(round(duration * rate)) + 1) / rate
    p = np.stack([-0.3 + 0.5 * acceleration * t**2, np.zeros_like(t), np.ones_like(t)], -1)
    est = StateEstimator(robot.anchors, config)
    for s, x in zip(t, cable_lengths(robot.anchors, p), strict=True):
        e = est.update(int(round(s * 1e9)), x)
    return float((acceleration * t[-1] - e.velocity[0]) / acceleration)


def velocity_filter(robot: RobotDescription) -> dict[str, Any]:
    default = EstimatorConfig()
    sweep = []
    for q in ACCELERATION_SWEEP:
        cfg = EstimatorConfig(acceleration_noise=q)
        row: dict[str, Any] = {"acceleration_noise": q,
                               "default": q == default.acceleration_noise}
        for rate in (100.0, 500.0):
            tag = f"{int(rate)}hz"
            row[f"lag_s_{tag}"] = lag_s(robot, cfg, rate)
            row[f"circle_velocity_rms_m_s_{tag}"] = circle_velocity_rms(
                robot, cfg, rate)["velocity_rms_m_s"]
        sweep.append(row)
    return {
        "trajectory": "circle r 0.5 m, period 10 s (0.314 m/s, 0.197 m/s^2), z 1 m",
        "encoder_quantum_m": ENCODER_QUANTUM, "rate_quantum_m_s": RATE_QUANTUM,
        "default_config": {k: getattr(default, k) for k in
                           ("length_noise", "rate_noise", "acceleration_noise", "stale_after")},
        "sweep": sweep,
        "finite_difference_100hz": circle_velocity_rms(robot, None, 100.0),
        "finite_difference_500hz": circle_velocity_rms(robot, None, 500.0),
        "default_100hz": circle_velocity_rms(robot, default, 100.0),
        "default_100hz_jitter_30pct": circle_velocity_rms(robot, default, 100.0, jitter=0.3),
        "default_fused_rates_100hz": circle_velocity_rms(robot, default, 100.0, rates=True),
    }


def run(points: int = 2000, seed: int = 0, repeat: int = 7) -> dict[str, Any]:
    robot = load_robot("cdpr4")
    return {
        "command": "python -m bench.fk_accuracy",
        "robot": robot.name,
        "encoder": {"bits": ENCODER_BITS, "drum_radius_m": 0.05, "quantum_m": ENCODER_QUANTUM},
        "length_noise_m": LENGTH_NOISE,
        "accuracy": accuracy(robot, points, seed),
        "accuracy_cdpr8_noise_free": accuracy(load_robot("cdpr8"), 200, seed)["noise_free_cold"],
        "timing": timing(robot, repeat),
        "velocity_filter": velocity_filter(robot),
    }


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.fk_accuracy", description=__doc__)
    parser.add_argument("--points", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    results = write_results(args.out, run(args.points, args.seed, args.repeat),
                            command=command_line("python -m bench.fk_accuracy", sys.argv[1:]))
    acc, tim = results["accuracy"], results["timing"]
    for name, row in acc.items():
        print(f"{name:18s} rms {row['rms_m'] * 1e6:9.3f} um  p95 {row['p95_m'] * 1e6:9.3f} um  "
              f"max {row['max_m'] * 1e6:9.3f} um  iterations <= {row['iterations_max']}")
    print(f"per call: warm {tim['warm_us']:.0f} us, cold {tim['cold_us']:.0f} us, scipy "
          f"least_squares {tim['scipy_least_squares_us']:.0f} us (x{tim['scipy_over_warm']:.0f}),"
          f" estimator update {tim['estimator_update_us']:.0f} us")
    vf = results["velocity_filter"]
    for row in vf["sweep"]:
        print(f"acceleration_noise {row['acceleration_noise']:5.2f}: lag "
              f"{row['lag_s_100hz'] * 1e3:5.1f} / {row['lag_s_500hz'] * 1e3:5.1f} ms, circle "
              f"{row['circle_velocity_rms_m_s_100hz'] * 1e3:5.2f} / "
              f"{row['circle_velocity_rms_m_s_500hz'] * 1e3:5.2f} mm/s at 100 / 500 Hz"
              + ("  (default)" if row["default"] else ""))
    print(f"finite differences: {vf['finite_difference_100hz']['velocity_rms_m_s'] * 1e3:.2f} / "
          f"{vf['finite_difference_500hz']['velocity_rms_m_s'] * 1e3:.2f} mm/s; default fused "
          f"with drive rates: {vf['default_fused_rates_100hz']['velocity_rms_m_s'] * 1e3:.2f} "
          "mm/s at 100 Hz")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
