"""Gain tuning per control period with scipy, on trajectories not used for evaluation.

One optimizer for every tunable controller kind (:data:`TUNABLE`): Nelder-Mead over the kind's
coordinates (the PID: log Kp, Ki, Kd; the model-based controller: the double pole of its PD
and log Ki), minimising :func:`tuning_cost` from the kind's start for ``dt``. The cost is that
of an objective (:data:`OBJECTIVES`): by default both protocols (the package's tables), or the
waypoint protocol only (for tables that score only it, as Table 1 does).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import minimize

from cdpr_ros import progress
from cdpr_ros.control.base import Controller
from cdpr_ros.control.gains import GAIN_DECIMALS
from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
from cdpr_ros.control.pid import PIDController, PIDGains
from cdpr_ros.evaluation.protocols import run_timed, run_waypoints
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import make_timed, waypoints
from cdpr_ros.rl.task import TaskConfig

# Tuning set: an off-centre, smaller, higher circle (waypoints and timed) and a few long
# point-to-point hops. None of these is the circle, spiral 1 or spiral 2 of the evaluation.
TUNING_CENTRE = (0.15, -0.1, 1.6)
TUNING_RADIUS = 0.35
HOPS = np.array([[0.0, 0.0, 1.2], [0.6, 0.4, 1.0], [-0.5, 0.6, 1.8], [-0.4, -0.7, 0.8],
                 [0.3, -0.2, 2.2], [0.0, 0.0, 1.2]])
# What the tuning cost sums: "both" (default): the waypoint protocol on the ring and the hops and
# timed tracking of the circle; "waypoint": the waypoint protocol's two terms only.
OBJECTIVES = ("both", "waypoint")


def _pid_start(robot: RobotDescription, dt: float) -> PIDGains:
    """Stable in discrete time (a double integrator under PD needs roughly Kp dt^2 / m and
    Kd dt / m below 1): Kp = 0.3 m / dt^2, Kd = 0.8 m / dt, Ki = Kp / 3, capped at the gains
    that suit dt = 0.1 s."""
    kp = min(30.0, 0.3 * robot.mass / dt**2)
    return PIDGains(kp=kp, ki=kp / 3.0, kd=min(10.0, 0.8 * robot.mass / dt))


def _pid_encode(gains: PIDGains, dt: float) -> np.ndarray:
    return np.log([gains.kp, gains.ki, gains.kd])


def _pid_decode(base: PIDGains, x: np.ndarray, dt: float) -> PIDGains:
    kp, ki, kd = np.exp(np.clip(x, -6.0, 7.0))
    return replace(base, kp=_stored(kp), ki=_stored(ki), kd=_stored(kd))


def _model_based_start(robot: RobotDescription, dt: float) -> ModelBasedGains:
    """Both PD poles at 0.1 (a little slower than deadbeat) and a small integral (a tenth of
    the three-period deadbeat's 1 / dt^3)."""
    return ModelBasedGains.double_pole(0.1, dt, ki=0.1 / dt**3)


def _pole_of(gains: ModelBasedGains, dt: float) -> float:
    """The double pole whose Kp is ``gains.kp`` (the inverse of ``double_pole``'s Kp)."""
    return float(np.clip(1.0 - np.sqrt(gains.kp) * dt, 1e-6, 1.0 - 1e-6))


def _model_based_encode(gains: ModelBasedGains, dt: float) -> np.ndarray:
    pole = _pole_of(gains, dt)
    return np.array([np.log(pole / (1.0 - pole)), np.log(max(gains.ki, 1e-12))])


def _model_based_decode(base: ModelBasedGains, x: np.ndarray, dt: float) -> ModelBasedGains:
    pole = float(1.0 / (1.0 + np.exp(-x[0])))  # in (0, 1)
    shaped = ModelBasedGains.double_pole(pole, dt)
    return replace(base, kp=_stored(shaped.kp), kd=_stored(shaped.kd),
                   ki=_stored(np.exp(np.clip(x[1], -12.0, 16.0))))


def _stored(value: float) -> float:
    """Rounded as the gains file stores it, so the file's tuning cost is that of its gains
    (the waypoint protocol's cost is not smooth)."""
    return round(float(value), GAIN_DECIMALS)


@dataclass(frozen=True)
class Tunable:
    """How to tune one controller kind: the gains dataclass, its start for a period, the
    controller, and the optimizer's coordinates (``encode``: gains -> x, ``decode``: the
    start's gains with x applied)."""

    gains_type: type
    start: Callable[[RobotDescription, float], Any]
    build: Callable[[RobotDescription, Any], Controller]
    encode: Callable[[Any, float], np.ndarray]
    decode: Callable[[Any, np.ndarray, float], Any]


TUNABLE: dict[str, Tunable] = {
    # log Kp, Ki, Kd
    "pid": Tunable(PIDGains, _pid_start, PIDController, _pid_encode, _pid_decode),
    # logit of the double pole of the PD (Kp, Kd from it), log Ki
    "model_based": Tunable(ModelBasedGains, _model_based_start, ModelBasedController,
                           _model_based_encode, _model_based_decode),
}


def tunable(kind: str) -> Tunable:
    if kind not in TUNABLE:
        raise ValueError(f"cannot tune {kind!r}: tunable controllers are {', '.join(TUNABLE)}")
    return TUNABLE[kind]


def _kind_of(gains: Any) -> Tunable:
    for spec in TUNABLE.values():
        if isinstance(gains, spec.gains_type):
            return spec
    raise ValueError(f"no tunable controller takes {type(gains).__name__}")


def tuning_cost(robot: RobotDescription, gains: Any, dt: float, mode: str = "fine",
                budget_s: float = 3.2, objective: str = "both") -> float:
    """Sum of RMS (m) on the tuning set, for the controller that ``gains`` (PIDGains,
    ModelBasedGains) belong to: the waypoint protocol on the ring and on the hops, plus (with
    ``objective`` "both") timed tracking of the ring's circle."""
    if objective not in OBJECTIVES:
        raise ValueError(f"tuning objective must be one of {OBJECTIVES}, got {objective!r}")
    build = _kind_of(gains).build
    steps = max(1, int(round(budget_s / dt)))
    config = TaskConfig(dt=dt, mode=mode, max_steps=steps)
    ring = waypoints("circle", 16, TUNING_CENTRE, TUNING_RADIUS)
    cost = 0.0
    for pts in (ring, HOPS):
        cost += run_waypoints(build(robot, gains), robot, pts, config).rms
    if objective == "waypoint":
        return float(cost)
    timed = make_timed("circle", period=8.0, centre=TUNING_CENTRE, radius=TUNING_RADIUS)
    cost += run_timed(build(robot, gains), robot, timed, dt, mode).rms
    return float(cost)


def tune(kind: str, robot: RobotDescription, dt: float, mode: str = "fine",
         start: Any = None, max_evals: int = 80,
         budget_s: float = 3.2, objective: str = "both",
         restarts: int = 0) -> tuple[Any, float]:
    """Nelder-Mead over the kind's coordinates from ``start`` (default: the kind's start for
    ``dt``) on the ``objective``'s :func:`tuning_cost`, then up to ``restarts`` more runs of
    ``max_evals`` each from the best point, while a run lowers the cost by more than 1 um (a
    simplex collapses early on the waypoint protocol's non-smooth cost); returns the best
    gains and their tuning cost. Fields the coordinates do not cover keep the start's values;
    the tuned ones are rounded as the gains file stores them."""
    if objective not in OBJECTIVES:
        raise ValueError(f"tuning objective must be one of {OBJECTIVES}, got {objective!r}")
    spec = tunable(kind)
    base: Any = spec.start(robot, dt) if start is None else start
    gains_type: Any = spec.gains_type
    if not isinstance(base, gains_type):
        raise ValueError(f"start gains for {kind} must be {gains_type.__name__}, got "
                         f"{type(base).__name__}")

    def cost(x: np.ndarray) -> float:
        value = tuning_cost(robot, spec.decode(base, x, dt), dt, mode, budget_s, objective)
        progress.advance()
        return value if np.isfinite(value) else 1e3

    x = spec.encode(base, dt)
    dim = len(x)
    best = np.inf
    for _ in range(1 + max(0, restarts)):
        res = minimize(cost, x, method="Nelder-Mead",
                       options={"maxfev": max_evals, "xatol": 0.02, "fatol": 1e-5,
                                "initial_simplex": x + np.vstack([np.zeros(dim),
                                                                  0.7 * np.eye(dim)])})
        gained = best - float(res.fun)
        if gained > 0:
            x, best = res.x, float(res.fun)
        if gained <= 1e-6:
            break
    return spec.decode(base, x, dt), best
