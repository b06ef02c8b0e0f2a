"""Stop requests and a bound on shutdown: a node told to stop is gone within a few seconds.

:class:`StopRequest` turns SIGINT and SIGTERM into a request the node loop sees, and nothing
else (issue #22): rclpy's own handlers shut the context down from the signal, under callbacks
still running (a publish then fails, and the EventsExecutor logs it FATAL with its stack), and
SIGINT also raised KeyboardInterrupt wherever the main thread was. With the request, the loop
stops spinning first, the nodes' ``close`` runs on a live context, and the context goes last.

Fast DDS can spin in ``destroy_participant`` for a minute at 100 % CPU (issue #11: a restarted
``sim_node`` ignored SIGINT and SIGTERM for > 50 s). :class:`ShutdownGuard` watches the stop
request and the rclpy context from a thread; from the signal (or the context going down, or
the node loop ending) the normal shutdown has ``grace`` seconds. The node's ``close``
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
from types import FrameType
from typing import Any

SHUTDOWN_GRACE_S = 5.0  # from the signal to a hard exit
CLOSE_LIMIT_S = 30.0  # extra time a running close() (files) gets before the hard exit
BACKSTOP_S = 2.0  # faulthandler, then SIGALRM, each this much after the previous bound
EXIT_HARD = 1
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """SIGINT / SIGTERM as a request to stop (see the module docstring); main thread only.

    The signal is seen at once by a thread (``signal.set_wakeup_fd``: written in C by the
    interpreter's handler, whichever thread the signal hits and whatever holds the GIL), which
    sets :attr:`event`; the Python-level handler does nothing, so no exception is raised.
    """

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: signal.Signals | None = None
        read, write = os.pipe()
        os.set_blocking(write, False)
        for sig in STOP_SIGNALS:
            signal.signal(sig, _requested)
        signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        threading.Thread(target=self._wait, args=(read,), name="cdpr-stop-request",
                         daemon=True).start()

    def _wait(self, read: int) -> None:
        while data := os.read(read, 1):  # one byte per signal that has a Python handler
            if data[0] in STOP_SIGNALS:
                self.signal = signal.Signals(data[0])
                self.event.set()
                return

    def is_set(self) -> bool:
        return self.event.is_set()


def _requested(signum: int, frame: FrameType | None) -> None:
    """The Python-level half of a stop signal: nothing (:class:`StopRequest` saw it)."""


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

    def watch(self, context: Any, stop: threading.Event | None = None) -> None:
        """Arm when ``context`` goes down or ``stop`` is set (:class:`StopRequest`), from a
        thread."""
        threading.Thread(target=self._run, args=(context, stop or threading.Event()),
                         name="cdpr-shutdown-guard", daemon=True).start()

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

    def _run(self, context: Any, stop: threading.Event) -> None:
        while self.deadline is None:
            if stop.is_set() or not context.ok():
                self.arm()
                break
            stop.wait(0.05)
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
