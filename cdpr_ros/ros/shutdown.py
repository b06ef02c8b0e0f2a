"""A bound on shutdown: once a node is told to stop, its process is gone within a few seconds.

Fast DDS can spin in ``destroy_participant`` for a minute at 100 % CPU (issue #11: a restarted
``sim_node`` ignored SIGINT and SIGTERM for > 50 s). :class:`ShutdownGuard` watches the rclpy
context from a thread; from the moment it goes down (SIGINT / SIGTERM: rclpy's handler shuts it
down) or the node loop ends, the normal shutdown has ``grace`` seconds. The node's ``close``
(files: the bag recorder's split and metadata) runs first and is waited for (up to
``close_limit`` more seconds); after that the DDS teardown is not: past the deadline the guard
prints one line, flushes the streams and leaves with ``os._exit(EXIT_HARD)``. Two backstops
that need no Python thread (the teardown may hold the GIL, or happen in the interpreter's
finalization): faulthandler's C watchdog (dumps the stuck stacks, exits 1) two seconds later,
and SIGALRM (default action: the kernel ends the process) two seconds after that.
"""

from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
import time
from typing import Any

SHUTDOWN_GRACE_S = 5.0  # from the signal to a hard exit
CLOSE_LIMIT_S = 30.0  # extra time a running close() (files) gets before the hard exit
BACKSTOP_S = 2.0  # faulthandler, then SIGALRM, each this much after the previous bound
EXIT_HARD = 1


class ShutdownGuard:
    """Bounds the shutdown of one node process (see the module docstring)."""

    def __init__(self, name: str, grace: float = SHUTDOWN_GRACE_S,
                 close_limit: float = CLOSE_LIMIT_S) -> None:
        self.name = name
        self.grace = grace
        self.close_limit = close_limit
        self.deadline: float | None = None
        self.closing = False
        self._lock = threading.Lock()

    def watch(self, context: Any) -> None:
        """Arm when ``context`` goes down (rclpy's SIGINT / SIGTERM handler), from a thread."""
        threading.Thread(target=self._run, args=(context,), name="cdpr-shutdown-guard",
                         daemon=True).start()

    def arm(self) -> None:
        """Start the bound now (idempotent); the last-resort SIGALRM goes with it."""
        with self._lock:
            if self.deadline is not None:
                return
            self.deadline = time.monotonic() + self.grace
        self._alarm(self.grace + self.close_limit + 2 * BACKSTOP_S)

    def close(self, close: Any) -> None:
        """Run the node's ``close`` (waited for), then set the GIL-free backstops for the
        rest: the DDS teardown that follows gets what is left of the grace."""
        self.arm()
        self.closing = True
        try:
            close()
        finally:
            self.closing = False
        self.backstops()

    def backstops(self) -> None:
        assert self.deadline is not None
        left = max(self.deadline - time.monotonic(), 0.0)
        faulthandler.dump_traceback_later(left + BACKSTOP_S, exit=True, file=sys.stderr)
        self._alarm(left + 2 * BACKSTOP_S)

    def _run(self, context: Any) -> None:
        while self.deadline is None:
            if not context.ok():
                self.arm()
                break
            time.sleep(0.05)
        assert self.deadline is not None
        while True:
            now = time.monotonic()
            if now >= self.deadline and not (
                    self.closing and now < self.deadline + self.close_limit):
                self.hard_exit()
            time.sleep(0.05)

    def hard_exit(self) -> None:
        print(f"[{self.name}] shutdown did not finish within {self.grace:g} s of the stop "
              "request (DDS teardown stuck): exiting hard", file=sys.stderr)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(EXIT_HARD)

    @staticmethod
    def _alarm(seconds: float) -> None:
        """SIGALRM in ``seconds`` (nodes install no handler for it: the kernel ends them)."""
        signal.alarm(max(1, math.ceil(seconds)))
