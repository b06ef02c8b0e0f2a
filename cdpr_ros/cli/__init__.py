"""Command-line entry points (argparse only): cdpr-eval, cdpr-train, cdpr-bag.

Stopped by Ctrl-C (SIGINT) or SIGTERM, each ends as the nodes do: exit status 0, no
traceback, one line on stderr, ``<prog>: interrupted by SIGINT`` (or ``SIGTERM``). What it had
finished stays written; the step it was in is dropped (a table, a policy, a reindexed
metadata.yaml is written at its step's end). A second signal while it stops ends it at once
(the signal's default action).
"""

from __future__ import annotations

import functools
import signal
import sys
from collections.abc import Callable
from types import FrameType
from typing import Protocol

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Main(Protocol):
    def __call__(self, argv: list[str] | None = None) -> int: ...


def interruptible(prog: str) -> Callable[[Main], Main]:
    """Wrap a CLI's ``main`` so that SIGINT / SIGTERM stop it as the module docstring says."""
    def wrap(main: Main) -> Main:
        @functools.wraps(main)
        def run(argv: list[str] | None = None) -> int:
            received: list[int] = []

            def on_signal(signum: int, frame: FrameType | None) -> None:
                received.append(signum)
                for sig in STOP_SIGNALS:  # a second one: the default action, at once
                    signal.signal(sig, signal.SIG_DFL)
                raise KeyboardInterrupt

            previous = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
            try:
                return main(argv)
            except KeyboardInterrupt:
                name = signal.Signals(received[0]).name if received else "SIGINT"
                print(f"{prog}: interrupted by {name}", file=sys.stderr)
                return 0
            finally:
                for sig, handler in previous.items():
                    if handler is not None:  # None: set outside Python, left as it is
                        signal.signal(sig, handler)
        return run
    return wrap
