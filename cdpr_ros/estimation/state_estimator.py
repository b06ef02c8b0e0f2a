"""End-effector position and velocity from stamped cable-length samples (the encoders).

Position: forward kinematics of each sample (:class:`~cdpr_ros.model.forward_kinematics.
ForwardKinematics`, warm-started from the previous one), published as measured: no filter
lag, and the encoders' resolution is the error (12-bit on a 0.05 m drum: ~40 um RMS).

Velocity: a constant-velocity Kalman filter per axis (state: position and velocity, driven by
white acceleration noise of spectral density ``acceleration_noise**2``), updated with the
forward-kinematics position and, when the sample carries length rates, with the velocity they
give through the Jacobian's pseudo-inverse. Why this filter:

* the stamps set the prediction step ``dt``, so irregular or missed samples need nothing
  special: the continuous-time process noise makes two steps of ``dt/2`` equal one of ``dt``;
* its two parameters are physical (the length noise of the encoders, how hard the robot can
  accelerate), and the measurement noise per axis follows the geometry (the dilution of
  precision of the forward kinematics), so the gain adapts over the workspace;
* position only, it is the optimal linear differentiator of the model (finite differences of
  quantised lengths are noise: 12-bit at 100 Hz gives ~5 mm/s RMS); with length rates (the
  drives' own velocity) it weights them against the positions by their stated noise, so it
  needs no lag at all when they are good. The cost of the filter is lag under acceleration:
  ``acceleration_noise`` sets the trade (larger: less lag, more noise), and
  ``python -m bench.fk_accuracy`` measures it on the circle (``results/forward_kinematics.json``).

The first sample, and the first after a gap longer than ``stale_after`` (or a stamp that jumps
back by more than that: a restarted clock), resets the filter: position from a cold-started
forward kinematics, velocity from the rates if any, else 0 with ``initial_velocity_std``.
A sample is rejected (:class:`SampleError`, with a reason key) when its lengths or rates
have the wrong count or are not finite, when its stamp is not after the previous one (within
``stale_after``), or when the forward kinematics does not converge; the filter is left as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from cdpr_ros.model.forward_kinematics import ForwardKinematics, velocity_from_rates


@dataclass(frozen=True)
class EstimatorConfig:
    """The estimator's parameters (SI units).

    ``length_noise`` (m): std of each measured cable length (12-bit encoders on a 0.05 m drum
    quantise to 77 um: 22 um std, plus calibration); ``rate_noise`` (m/s): std of each measured
    length rate; ``acceleration_noise`` (m/s^1.5): square root of the white acceleration's
    spectral density (larger: less lag, more noise); ``initial_velocity_std`` (m/s): velocity
    uncertainty on a reset without rates; ``stale_after`` (s): a longer gap between stamps
    resets the filter; ``use_rates``: fuse the length rates when a sample has them;
    ``fk_tolerance`` (m) and ``fk_max_iterations``: the forward kinematics' stop rules.
    """

    length_noise: float = 5e-5
    rate_noise: float = 2e-3
    acceleration_noise: float = 0.1
    initial_velocity_std: float = 1.0
    stale_after: float = 0.1
    use_rates: bool = True
    fk_tolerance: float = 1e-10
    fk_max_iterations: int = 30

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "use_rates":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"estimator {f.name} must be a finite number > 0, got {value!r}")


class SampleError(ValueError):
    """A sample the estimator refused; ``reason`` is a short key for counting."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


REJECT_REASONS = ("wrong_length", "invalid_length", "invalid_rate", "stamp_order",
                  "no_solution")
"""Every ``SampleError.reason``."""


@dataclass(frozen=True)
class Estimate:
    """The state at ``stamp_ns``: ``position`` (m) from the forward kinematics, ``velocity``
    (m/s) from the filter, ``residual_rms`` (m) of the lengths at ``position``, the forward
    kinematics' ``iterations``, and ``reset``: the filter (re)started on this sample."""

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    residual_rms: float
    iterations: int
    reset: bool


class StateEstimator:
    """Forward kinematics plus a per-axis constant-velocity Kalman filter (see the module)."""

    def __init__(self, anchors: np.ndarray, config: EstimatorConfig | None = None) -> None:
        self.config = config if config is not None else EstimatorConfig()
        self.fk = ForwardKinematics(anchors, tolerance=self.config.fk_tolerance,
                                    max_iterations=self.config.fk_max_iterations)
        self.resets = 0
        self.reset()

    @property
    def n_cables(self) -> int:
        return self.fk.n_cables

    def reset(self) -> None:
        """Forget everything: the next sample starts the filter and the forward kinematics cold."""
        self.fk.reset()
        self.stamp_ns: int | None = None
        self._p = np.zeros(3)  # filter state per axis: position, velocity
        self._v = np.zeros(3)
        self._ppp = np.zeros(3)  # covariance per axis: P_pp, P_pv, P_vv
        self._ppv = np.zeros(3)
        self._pvv = np.zeros(3)

    def _check(self, lengths: ArrayLike,
               rates: ArrayLike | None) -> tuple[np.ndarray, np.ndarray | None]:
        n = self.n_cables
        arr = np.asarray(lengths, dtype=np.float64)
        if arr.shape != (n,):
            raise SampleError("wrong_length", f"expected {n} cable lengths, got {arr.size}")
        try:
            self.fk.check_lengths(arr)
        except ValueError as exc:
            raise SampleError("invalid_length", str(exc)) from None
        if rates is None or not self.config.use_rates:
            return arr, None
        rate = np.asarray(rates, dtype=np.float64)
        if rate.size == 0:
            return arr, None
        if rate.shape != (n,):
            raise SampleError("wrong_length", f"expected {n} length rates, got {rate.size}")
        if not all(math.isfinite(v) for v in rate.tolist()):
            raise SampleError("invalid_rate", f"length rates must be finite, got "
                                 f"{rate.tolist()}")
        return arr, rate

    def update(self, stamp_ns: int, lengths: ArrayLike,
               rates: ArrayLike | None = None) -> Estimate:
        """Take one sample: cable ``lengths`` (m) measured at ``stamp_ns``, optionally their
        ``rates`` (m/s, empty = none). Raises :class:`SampleError` (state unchanged)."""
        arr, rate = self._check(lengths, rates)
        cfg = self.config
        stale_ns = cfg.stale_after * 1e9
        start = self.stamp_ns is None
        dt = 0.0
        if self.stamp_ns is not None:
            delta = stamp_ns - self.stamp_ns
            if delta > stale_ns or delta < -stale_ns:
                start = True  # a gap, or the clock jumped back (a restart): begin again
            elif delta <= 0:
                raise SampleError("stamp_order", f"stamp {stamp_ns} ns is not after the "
                                     f"previous sample's {self.stamp_ns} ns")
            else:
                dt = delta * 1e-9
        if start:
            self.fk.reset()
        sol = self.fk.solve(arr)
        if not sol.converged:
            raise SampleError("no_solution", f"forward kinematics did not converge in "
                                 f"{sol.iterations} iterations (residual "
                                 f"{sol.residual_rms:.3g} m)")
        var_p = (cfg.length_noise * sol.dilution) ** 2
        v_meas = var_v = None
        if rate is not None:
            v_meas = velocity_from_rates(sol.jacobian, rate)
            var_v = (cfg.rate_noise * sol.dilution) ** 2
        if start:
            self._start(sol.position, var_p, v_meas, var_v)
            if self.stamp_ns is not None:
                self.resets += 1
        else:
            self._predict(dt)
            self._correct_position(sol.position, var_p)
            if v_meas is not None and var_v is not None:
                self._correct_velocity(v_meas, var_v)
        self.stamp_ns = int(stamp_ns)
        return Estimate(self.stamp_ns, sol.position, self._v.copy(), sol.residual_rms,
                        sol.iterations, start)

    # --- the filter, three independent axes at once -----------------------------------------

    def _start(self, position: np.ndarray, var_p: np.ndarray, v_meas: np.ndarray | None,
               var_v: np.ndarray | None) -> None:
        self._p = position.copy()
        self._ppp = var_p.copy()
        self._ppv = np.zeros(3)
        if v_meas is not None and var_v is not None:
            self._v, self._pvv = v_meas.copy(), var_v.copy()
        else:
            self._v = np.zeros(3)
            self._pvv = np.full(3, self.config.initial_velocity_std ** 2)

    def _predict(self, dt: float) -> None:
        q = self.config.acceleration_noise ** 2
        self._p = self._p + dt * self._v
        self._ppp = self._ppp + dt * (2.0 * self._ppv + dt * self._pvv) + q * dt ** 3 / 3.0
        self._ppv = self._ppv + dt * self._pvv + q * dt * dt / 2.0
        self._pvv = self._pvv + q * dt

    def _correct_position(self, z: np.ndarray, r: np.ndarray) -> None:
        s = self._ppp + r
        k_p, k_v = self._ppp / s, self._ppv / s
        innovation = z - self._p
        self._p = self._p + k_p * innovation
        self._v = self._v + k_v * innovation
        self._pvv = self._pvv - k_v * self._ppv
        self._ppv = self._ppv * (r / s)
        self._ppp = self._ppp * (r / s)

    def _correct_velocity(self, z: np.ndarray, r: np.ndarray) -> None:
        s = self._pvv + r
        k_p, k_v = self._ppv / s, self._pvv / s
        innovation = z - self._v
        self._p = self._p + k_p * innovation
        self._v = self._v + k_v * innovation
        self._ppp = self._ppp - k_p * self._ppv
        self._ppv = self._ppv * (r / s)
        self._pvv = self._pvv * (r / s)
