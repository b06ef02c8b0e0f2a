"""Subscription callbacks that take the message info, under either executor.

rclpy gives the message info to a callback whose signature takes two arguments: the
SingleThreadedExecutor calls it with ``(message, info)``, but the Jazzy EventsExecutor passes
the ``(message, info)`` tuple as one argument (its ``HandleSubscriptionReady`` calls
``callback(msg_info)``), so a plain two-argument callback fails there (a SystemError out of
``spin_once``). :func:`with_message_info` signs for two arguments and accepts both calls.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

_TWO = inspect.Signature([inspect.Parameter(name, inspect.Parameter.POSITIONAL_ONLY)
                          for name in ("message", "info")])


def with_message_info(fn: Callable[[Any, Any], None]) -> Callable[..., None]:
    """A subscription callback that calls ``fn(message, info)`` whichever executor runs it."""
    def callback(*args: Any) -> None:
        message, info = args if len(args) == 2 else args[0]  # EventsExecutor: one tuple
        fn(message, info)

    callback.__signature__ = _TWO  # type: ignore[attr-defined]
    return callback
