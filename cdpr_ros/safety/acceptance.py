"""Command acceptance: which tension commands may reach the robot, and why the others may not.

Checks, cheapest first, so a flood of bad commands costs little each: length, stamp (lockstep:
the stamp of the current step; real time: not older than ``max_command_age`` against the
receiving clock, not further than ``future_tolerance`` ahead of it, not older than the last
accepted stamp), finite values, range. Out-of-range values within ``clip_tolerance`` of the
limits are clipped (a controller's own clip to the same limits may land a rounding error
outside them); beyond it the command is rejected, so a wholly out-of-range command such as
``[-1] * 4`` never becomes "drop the load": the robot keeps what it holds and the watchdog
applies. An optional rate limit (N/s, 0 = off) bounds each tension's change from the last
accepted command over the stamp difference.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class Reason(enum.Enum):
    """Why a command was rejected (the diagnostics key is the value)."""

    LENGTH = "wrong_length"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    STALE = "stale"
    FUTURE = "future"
    OLDER = "older_than_last"
    WRONG_STAMP = "wrong_stamp"  # lockstep: not the stamp of the current step
    MALFORMED = "malformed"  # bytes that are no CableForces (cdpr_ros.ros.raw_cdr)


@dataclass
class AcceptanceConfig:
    """The limits and tolerances of :class:`CommandAcceptance` (times in s, tensions in N)."""

    n_cables: int
    tension_min: float
    tension_max: float
    clip_tolerance: float = 0.01
    max_command_age: float = 0.5  # 0 = off
    future_tolerance: float = 0.05
    rate_limit: float = 0.0  # N/s, 0 = off

    def __post_init__(self) -> None:
        for name in ("clip_tolerance", "max_command_age", "future_tolerance", "rate_limit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if not self.tension_min <= self.tension_max:
            raise ValueError(f"tension_min {self.tension_min} > tension_max {self.tension_max}")


class Verdict(NamedTuple):
    """The tensions to apply (None: rejected), the reason if rejected, whether adjusted."""

    tensions: np.ndarray | None
    reason: Reason | None = None
    clipped: bool = False
    rate_limited: bool = False


@dataclass
class AcceptanceCounts:
    """Accepted commands, adjusted ones, and rejections by reason."""

    accepted: int = 0
    clipped: int = 0
    rate_limited: int = 0
    rejected: dict[Reason, int] = field(default_factory=lambda: {r: 0 for r in Reason})

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class CommandAcceptance:
    """Check each command against :class:`AcceptanceConfig`; count what it decided."""

    def __init__(self, config: AcceptanceConfig) -> None:
        self.config = config
        self.counts = AcceptanceCounts()
        self.last_stamp_ns: int | None = None
        self.last_tensions: np.ndarray | None = None

    def _reject(self, reason: Reason) -> Verdict:
        self.counts.rejected[reason] += 1
        return Verdict(None, reason)

    def malformed(self) -> Verdict:
        """Count a command whose bytes could not be read at all."""
        return self._reject(Reason.MALFORMED)

    def check(self, tensions: Sequence[float] | np.ndarray, stamp_ns: int, now_ns: int,
              expected_ns: int | None = None) -> Verdict:
        """Decide on ``tensions`` stamped ``stamp_ns``, received at ``now_ns``.

        ``expected_ns`` (lockstep) is the only stamp accepted; then the age checks are skipped.
        """
        cfg = self.config
        if len(tensions) != cfg.n_cables:
            return self._reject(Reason.LENGTH)
        if expected_ns is not None:
            if stamp_ns != expected_ns:
                return self._reject(Reason.WRONG_STAMP)
        else:
            if cfg.max_command_age > 0 and now_ns - stamp_ns > cfg.max_command_age * 1e9:
                return self._reject(Reason.STALE)
            if stamp_ns - now_ns > cfg.future_tolerance * 1e9:
                return self._reject(Reason.FUTURE)
            if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
                return self._reject(Reason.OLDER)
        arr = np.array(tensions, dtype=np.float64)
        if not np.isfinite(arr).all():
            return self._reject(Reason.NON_FINITE)
        low, high, tol = cfg.tension_min, cfg.tension_max, cfg.clip_tolerance
        lo, hi = float(arr.min()), float(arr.max())
        if lo < low - tol or hi > high + tol:
            return self._reject(Reason.OUT_OF_RANGE)
        clipped = lo < low or hi > high
        if clipped:
            np.clip(arr, low, high, out=arr)
        limited = False
        if cfg.rate_limit > 0 and self.last_tensions is not None and self.last_stamp_ns is not None:
            step = cfg.rate_limit * max(stamp_ns - self.last_stamp_ns, 0) * 1e-9
            bounded = np.clip(arr, self.last_tensions - step, self.last_tensions + step)
            limited = bool(np.any(bounded != arr))
            arr = bounded
        self.counts.accepted += 1
        self.counts.clipped += int(clipped)
        self.counts.rate_limited += int(limited)
        self.last_stamp_ns = stamp_ns
        self.last_tensions = arr
        return Verdict(arr, None, clipped, limited)

    def forget(self) -> None:
        """Drop the last stamp and tensions (after a reset of the robot or of the clock)."""
        self.last_stamp_ns = None
        self.last_tensions = None
