"""Shared pieces of the cdpr_ros nodes: QoS, parameter descriptors, conversions, main loop."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

# Topic names, relative: a namespace or remapping moves the whole graph.
STATE_TOPIC = "cdpr/state"
COMMAND_TOPIC = "cdpr/cable_forces"
SETPOINT_TOPIC = "cdpr/setpoint"
MARKERS_TOPIC = "cdpr/markers"

# State: reliable so lockstep never loses a period; keep-last 5 = 50 ms at 100 Hz, enough for a
# controller that only wants the newest sample, bounded so a stalled reader never lags.
STATE_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Commands: reliable, a few periods deep; the robot holds the newest.
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Setpoints: reliable and transient-local (latched), so a controller started late still gets
# the current waypoint.
SETPOINT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
MARKER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


def describe(description: str, *, low: float | None = None, high: float | None = None,
             integer: bool = False, read_only: bool = False,
             constraints: str = "") -> ParameterDescriptor:
    """A ParameterDescriptor with an optional numeric range."""
    desc = ParameterDescriptor(description=description, read_only=read_only,
                               additional_constraints=constraints)
    if low is not None and high is not None:
        if integer:
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                            to_value=float(high), step=0.0)]
    return desc


def rejected(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accepted() -> SetParametersResult:
    return SetParametersResult(successful=True)


def finite_vector(value: Sequence[float], length: int, name: str) -> np.ndarray:
    """Check a list parameter/field: ``length`` finite floats (raises ValueError)."""
    arr = np.asarray(list(value), dtype=np.float64)
    if arr.shape != (length,):
        raise ValueError(f"{name} needs {length} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def topic_names_error(topics: Sequence[str] | None) -> str:
    """'' if every name is a valid topic name (made absolute), else the reason."""
    from rclpy.validate_full_topic_name import validate_full_topic_name

    for topic in topics or ():
        try:
            validate_full_topic_name(topic if topic.startswith("/") else "/" + topic)
        except Exception as exc:  # NameValidationException / InvalidTopicNameException
            return f"invalid topic name {topic!r}: {' '.join(str(exc).split())}"
    return ""


def stamp_to_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp_cls: Callable[..., Any]) -> Any:
    return stamp_cls(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def xyz(vec: Any) -> np.ndarray:
    return np.array([vec.x, vec.y, vec.z], dtype=np.float64)


def set_xyz(target: Any, values: np.ndarray) -> None:
    target.x, target.y, target.z = (float(v) for v in values)


def make_executor(kind: str):
    """``events`` (rclpy's EventsExecutor: about half the round-trip latency here) or
    ``single`` (SingleThreadedExecutor, the fallback)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    raise ValueError(f"unknown executor {kind!r}; expected 'events' or 'single'")


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, spin the node until Ctrl-C / SIGTERM, shut down cleanly.

    The executor comes from ``CDPR_EXECUTOR`` (``events`` by default, ``single`` to fall back).
    rclpy's signal handlers turn SIGINT and SIGTERM into a context shutdown, which ends the loop.
    """
    import rclpy
    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation

    try:
        rclpy.init(args=sys.argv if args is None else args)
    except rclpy_implementation.RCLError as exc:  # e.g. a malformed --ros-args rule
        print(f"error: {exc}".split(", at ")[0], file=sys.stderr)
        return 2
    node = None
    try:
        node = factory()
        executor = make_executor(os.environ.get("CDPR_EXECUTOR", "events"))
        executor.add_node(node)
        # spin_once in a loop rather than spin(): the EventsExecutor's spin() never returns to
        # Python, so Ctrl-C / SIGTERM would go unnoticed (measured here).
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, FileNotFoundError, RuntimeError, ParameterException,
            NameValidationException) as exc:
        # Bad parameters or files at start-up: one clear line, no traceback spew.
        name = node.get_name() if node is not None else os.path.basename(sys.argv[0])
        print(f"[{name}] error: {exc}", file=sys.stderr)
        return 1
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


def period_of(rate_hz: float) -> float:
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a positive number of Hz, got {rate_hz}")
    return 1.0 / rate_hz
