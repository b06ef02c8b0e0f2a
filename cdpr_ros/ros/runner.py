"""Run one node: rclpy init, the executor, Ctrl-C / SIGTERM, one-line start-up errors."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

from rclpy.node import Node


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
