"""Message field conversions: stamps to and from nanoseconds, Vector3/Point to numpy."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def stamp_to_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp_cls: Callable[..., Any]) -> Any:
    return stamp_cls(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def xyz(vec: Any) -> np.ndarray:
    return np.array([vec.x, vec.y, vec.z], dtype=np.float64)


def set_xyz(target: Any, values: np.ndarray) -> None:
    target.x, target.y, target.z = (float(v) for v in values)
