"""What the graph benchmarks (``bench.soak``, ``bench.servo_round_trip``) share: the DDS
environment their node processes run in, and per-process CPU and memory from /proc."""

from __future__ import annotations

import os
import random
import re
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def isolated_env(base: dict[str, str] | None = None, log_prefix: str = "cdpr-bench-log-"
                 ) -> dict[str, str]:
    """``base`` (os.environ) with DDS kept on this host as ``make demo`` keeps it: the
    loopback Fast DDS profile, the range left to it, a private domain unless one is set, logs
    in a temp dir unless set (README "Network")."""
    env = dict(os.environ if base is None else base)
    profile = str(ROOT / "config" / "fastdds_loopback.xml")
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = profile
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
    env.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix=log_prefix))
    return env


def rss_bytes(pid: int) -> int:
    """Resident memory of process ``pid``, bytes."""
    text = Path(f"/proc/{pid}/status").read_text()
    match = re.search(r"^VmRSS:\s+(\d+) kB", text, re.M)
    if match is None:
        raise RuntimeError(f"no VmRSS for pid {pid}")
    return int(match.group(1)) * 1024


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (all its threads), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_ticks() -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs from /proc/stat."""
    values = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = values[3] + values[4]  # idle + iowait
    return sum(values) - idle, sum(values)
