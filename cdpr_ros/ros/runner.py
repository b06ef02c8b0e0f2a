"""Run one node (or several composed in one process): rclpy init, the executor, Ctrl-C /
SIGTERM, one-line start-up errors."""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml
from rclpy.executors import Executor
from rclpy.node import Node

from cdpr_ros.ros.introspection import apply_service_introspection
from cdpr_ros.ros.scheduling import THREAD_PRIORITY, apply_thread_priority
from cdpr_ros.ros.shutdown import ShutdownGuard, StopRequest


def make_executor(kind: str) -> Executor:
    """``events`` (rclpy's EventsExecutor: about half the round-trip latency here) or
    ``single`` (SingleThreadedExecutor, the fallback)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    raise ValueError(f"unknown executor {kind!r}; expected 'events' or 'single'")


def params_files(args: Sequence[str]) -> list[str]:
    """The files given with ``--params-file`` in ``args``."""
    return [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == "--params-file"]


def parameter_source(args: Sequence[str], node_name: str, parameter: str) -> str:
    """Where ``parameter`` of ``node_name`` was set: ``params file <path>`` (the last file that
    sets it for this node or for ``/**``), ``-p``, or '' if neither is known."""
    found = ""
    for path in params_files(args):
        try:
            data = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError):
            continue
        for key, section in (data or {}).items() if isinstance(data, dict) else ():
            name = str(key).strip("/").rsplit("/", 1)[-1]
            params = section.get("ros__parameters") if isinstance(section, dict) else None
            if name in (node_name, "**") and isinstance(params, dict) and parameter in params:
                found = f"params file {path}"
    if any(a.startswith(f"{parameter}:=") for a in args):
        found = found or "-p"
    return found


def parameter_error(exc: Exception, args: Sequence[str], node_name: str) -> str:
    """rclpy's ParameterException (its text ends with ``: <name>``) with where it was set."""
    text = str(exc)
    parameter = text.rsplit(": ", 1)[-1].strip("[]' ")
    source = parameter_source(args, node_name, parameter)
    where = f" ({source})" if source else ""
    files = params_files(args)
    if not source and files:
        where = f" (params files: {', '.join(files)})"
    return f"parameter {parameter!r}{where}: {text.rsplit(': ', 1)[0]}"


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, spin the node until Ctrl-C / SIGTERM, shut down within a bound.

    The executor comes from ``CDPR_EXECUTOR`` (``events`` by default, ``single`` to fall back).
    SIGINT and SIGTERM are a :class:`~cdpr_ros.ros.shutdown.StopRequest` (no exception, no
    context shutdown under running callbacks): the loop ends at its next turn, and from the
    signal on :class:`~cdpr_ros.ros.shutdown.ShutdownGuard` bounds the rest: the node's
    ``close`` first (on a live context), then the DDS teardown, and a hard exit if that is
    stuck. A stop, also one that comes while the node is being made, exits 0 with no
    traceback (issue #22).
    """
    return run_nodes([factory], args)


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
              names: Sequence[str] = ()) -> int:
    """:func:`run_node` for several nodes in this one process, on one executor (composed mode,
    as ROS 2 components run): made in order, closed in reverse order. Each takes the
    command line's ``--ros-args`` (a params file's sections by node name; ``-p`` reaches every
    node); the highest ``thread_priority`` asked for is the process's. ``names``: the node
    each factory makes, for an error raised while it is made."""
    import rclpy
    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else args
    # SIGINT / SIGTERM: our request, not rclpy's handlers (cdpr_ros.ros.shutdown); signal
    # handlers can only be set from the main thread: elsewhere rclpy's are kept.
    main = threading.current_thread() is threading.main_thread()
    stop = StopRequest() if main else None
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO if main
                   else SignalHandlerOptions.ALL)
    except rclpy_implementation.RCLError as exc:  # e.g. a malformed --ros-args rule
        print(f"error: {exc}".split(", at ")[0], file=sys.stderr)
        return 2
    guard = ShutdownGuard(os.path.basename(argv[0]) if argv else "node")
    guard.watch(rclpy.get_default_context(), stop.event if stop is not None else None)
    nodes: list[Node] = []
    spinning = False
    try:
        for i, factory in enumerate(factories):
            if i < len(names):
                guard.name = names[i]
            nodes.append(factory())
            guard.name = nodes[-1].get_name()
            apply_service_introspection(nodes[-1])
        # before the executor: its threads inherit it
        apply_thread_priority(max(nodes, key=_thread_priority))
        guard.name = "+".join(node.get_name() for node in nodes)
        executor = make_executor(os.environ.get("CDPR_EXECUTOR", "events"))
        for node in nodes:
            executor.add_node(node)
        # spin_once in a loop rather than spin(): the EventsExecutor's spin() never returns to
        # Python, so Ctrl-C / SIGTERM would go unnoticed (measured here).
        spinning = True
        while rclpy.ok() and not (stop is not None and stop.is_set()):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not rclpy.ok():
            # Raised once the context was shut down (by rclpy's handlers off the main thread,
            # or by the node itself: the bag player when done). Spinning, the EventsExecutor
            # can still hand a callback an entity being torn down (seen at a 500 Hz sim's
            # stop: "Unable to convert call argument '0' to Python object"); starting, the
            # node's next rclpy call fails ("rclpy.init() has not been called"). The node was
            # told to stop and stopped; say so in one line and exit 0.
            when = "shutting down" if spinning else "starting"
            print(f"[{guard.name}] note: {' '.join(str(exc).split())} (raised while {when})",
                  file=sys.stderr)
            return 0
        if isinstance(exc, ParameterException):  # wrong type, out of range, read-only, ...
            print(f"[{guard.name}] error: {parameter_error(exc, argv, guard.name)}",
                  file=sys.stderr)
            return 1
        if isinstance(exc, (ValueError, FileNotFoundError, RuntimeError,
                            NameValidationException)):
            # Bad parameters or files at start-up: one clear line, no traceback spew.
            print(f"[{guard.name}] error: {exc}", file=sys.stderr)
            return 1
        raise
    finally:
        guard.arm()
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            guard.close(close if close is not None else lambda: None)
            node.destroy_node()
        if not nodes:
            guard.backstops()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


def _thread_priority(node: Node) -> int:
    return int(node.get_parameter(THREAD_PRIORITY).value) if node.has_parameter(
        THREAD_PRIORITY) else 0
