"""Real-time scheduling of a whole process: SCHED_FIFO on every one of its threads.

A 500 Hz loop has 2 ms per period; on a shared machine the normal scheduler delays a
process by more than that now and then, and the period is lost (an rcl timer skips it). A
process under SCHED_FIFO runs before every normal one as soon as it is ready, which is what
``ros2_control``'s ``thread_priority`` (default 50) does for its control loop. The kernel keeps
``/proc/sys/kernel/sched_rt_runtime_us`` (95 % by default) as a cap, so a runaway real-time
process cannot lock up the machine. Needs CAP_SYS_NICE (root) or an ``rtprio`` limit
(``/etc/security/limits.conf``: ``@realtime - rtprio 99``).
"""

from __future__ import annotations

import os
from pathlib import Path

MAX_PRIORITY = 99


def threads_of(pid: int) -> list[int]:
    """The thread ids of process ``pid`` (0: this one)."""
    task = Path(f"/proc/{pid or os.getpid()}/task")
    return sorted(int(t.name) for t in task.iterdir())


def set_fifo_priority(priority: int, pid: int = 0) -> int:
    """Put every thread of process ``pid`` (0: this one) under SCHED_FIFO at ``priority``
    (1-99); threads it starts later inherit it from the thread that starts them. Returns how
    many threads were set. Raises ValueError for a priority out of range and PermissionError
    (saying what is needed) where the process may not.
    """
    if not 1 <= priority <= MAX_PRIORITY:
        raise ValueError(f"SCHED_FIFO priority must be 1 to {MAX_PRIORITY}, got {priority}")
    param = os.sched_param(priority)
    threads = threads_of(pid)
    for tid in threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except PermissionError as exc:
            raise PermissionError(
                f"SCHED_FIFO priority {priority} not permitted ({exc.strerror}): needs "
                "CAP_SYS_NICE or an rtprio limit of at least that (limits.conf)") from None
        except ProcessLookupError:  # the thread ended meanwhile
            continue
    return len(threads)


def scheduling_of(pid: int) -> set[tuple[str, int]]:
    """The (policy name, priority) pairs of the threads of process ``pid``."""
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO",
             os.SCHED_RR: "SCHED_RR", os.SCHED_BATCH: "SCHED_BATCH",
             os.SCHED_IDLE: "SCHED_IDLE"}
    found = set()
    for tid in threads_of(pid):
        try:
            policy = os.sched_getscheduler(tid)
            found.add((names.get(policy, str(policy)), os.sched_getparam(tid).sched_priority))
        except ProcessLookupError:
            continue
    return found
