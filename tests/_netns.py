"""Two "hosts" on one machine for tests: two network namespaces joined by a veth pair.

Each host runs its DDS with config/fastdds_two_hosts.xml on its veth address (``Host.env``), so
its nodes reach the other host only over the veth link, which a test can cut (``set_link``).
Commands in a host are prefixed with ``Host.prefix`` (``ip netns exec <ns>``, which execs the
command: the process keeps its pid and takes signals). ``Observer`` is a GraphClient inside a
namespace (tests/_netns_observer.py as a subprocess), streaming what it sees back as JSON lines.
Needs root and iproute2 (``ip``, ``ss``); ``make_hosts`` raises ``NetnsUnavailableError`` otherwise.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PROFILE = Path(__file__).resolve().parents[1] / "config" / "fastdds_two_hosts.xml"
OBSERVER = Path(__file__).resolve().parent / "_netns_observer.py"
SUBNET = "10.231.0"  # private to the two namespaces: nothing outside them sees it


class NetnsUnavailableError(RuntimeError):
    """Network namespaces cannot be made here (the reason is the message)."""


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed: {result.stderr.strip()}")


@dataclass
class Host:
    """One namespace: its name, veth interface, the address on it and the other host's."""

    ns: str
    iface: str
    address: str
    peer: str

    @property
    def prefix(self) -> list[str]:
        return ["ip", "netns", "exec", self.ns]

    def env(self, base: dict[str, str]) -> dict[str, str]:
        """``base`` with the two-hosts Fast DDS profile on this host's address."""
        env = dict(base)
        env.update(FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE),
                   FASTDDS_DEFAULT_PROFILES_FILE=str(PROFILE),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="SYSTEM_DEFAULT", ROS_STATIC_PEERS="",
                   CDPR_DDS_ADDRESS=self.address, CDPR_DDS_PEER=self.peer)
        return env

    def set_link(self, up: bool) -> None:
        """Bring this end of the veth link up or down (down: the other end loses carrier)."""
        _ip("-n", self.ns, "link", "set", self.iface, "up" if up else "down")

    def wait_carrier(self, timeout: float = 10.0) -> None:
        """Wait until this end of the link has carrier (operstate UP), which a veth pair gets
        ~0.7 s after both ends are set up. Fast DDS leaves out of its whitelist an interface that
        is not running when a participant starts, and that node then never talks (CI: the
        trajectory publisher, the lightest node, started first and found no interface)."""
        end = time.monotonic() + timeout
        while True:
            state = subprocess.run(["ip", "-n", self.ns, "-o", "link", "show", self.iface],
                                   capture_output=True, text=True, timeout=10).stdout
            if " state UP " in state and "NO-CARRIER" not in state:
                return
            if time.monotonic() > end:
                raise TimeoutError(f"{self.iface} in {self.ns} has no carrier after {timeout} s: "
                                   f"{state.strip()}")
            time.sleep(0.05)

    def udp_sockets(self) -> list[tuple[str, set[int]]]:
        """``(local address:port, pids)`` of every UDP socket in this namespace (``ss -uanp``)."""
        return udp_sockets(self.prefix)


def udp_sockets(prefix: list[str] | None = None) -> list[tuple[str, set[int]]]:
    """``(local address:port, pids)`` of the UDP sockets ``ss -uanp`` lists (after ``prefix``)."""
    out = subprocess.run([*(prefix or []), "ss", "-uanpH"], capture_output=True, text=True,
                         timeout=10, check=True).stdout
    found = []
    for line in out.splitlines():
        fields = line.split()
        if len(fields) < 4:
            continue
        pids = {int(part.split(",")[0]) for part in line.split("pid=")[1:]}
        found.append((fields[3], pids))
    return found


def make_hosts() -> tuple[Host, Host]:
    """Two fresh namespaces with unique names joined by a veth pair: (robot, controller)."""
    if os.geteuid() != 0:
        raise NetnsUnavailableError("needs root to create network namespaces")
    for tool in ("ip", "ss"):
        if shutil.which(tool) is None:
            raise NetnsUnavailableError(f"`{tool}` (iproute2) not found")
    tag = secrets.token_hex(3)
    robot = Host(f"cdpr-robot-{tag}", f"cdr{tag}", f"{SUBNET}.1", f"{SUBNET}.2")
    ctl = Host(f"cdpr-ctl-{tag}", f"cdc{tag}", f"{SUBNET}.2", f"{SUBNET}.1")
    try:
        _ip("netns", "add", robot.ns)
    except RuntimeError as exc:  # EPERM in a container without CAP_SYS_ADMIN, no netns support
        raise NetnsUnavailableError(str(exc)) from exc
    try:
        _ip("netns", "add", ctl.ns)
        _ip("link", "add", robot.iface, "netns", robot.ns, "type", "veth",
            "peer", "name", ctl.iface, "netns", ctl.ns)
        for host in (robot, ctl):
            _ip("-n", host.ns, "addr", "add", f"{host.address}/24", "dev", host.iface)
            _ip("-n", host.ns, "link", "set", "lo", "up")
            host.set_link(True)
        for host in (robot, ctl):
            host.wait_carrier()
    except (RuntimeError, TimeoutError) as exc:
        remove_hosts((robot, ctl))
        raise NetnsUnavailableError(str(exc)) from exc
    return robot, ctl


def remove_hosts(hosts: tuple[Host, ...]) -> None:
    """Delete the namespaces (and so the veth pair); a missing one is skipped."""
    for host in hosts:
        subprocess.run(["ip", "netns", "del", host.ns], capture_output=True, timeout=10)


class Observer:
    """A GraphClient in ``host``'s namespace: what it receives arrives in ``events`` by kind
    (``state``, ``cmd``, ``sp``, ``diag``: dicts with ``t`` = time.monotonic() at receipt, the
    machine's clock, the same in every namespace); ``request`` calls it."""

    def __init__(self, host: Host, env: dict[str, str], log_path: Path) -> None:
        self.log = log_path.open("wb")
        self.proc = subprocess.Popen(
            [*host.prefix, sys.executable, str(OBSERVER)], env=host.env(env),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log, text=True, bufsize=1)
        self.events: dict[str, list[dict[str, Any]]] = {
            "state": [], "cmd": [], "sp": [], "diag": [], "reply": []}
        self.other: list[str] = []  # lines that are not events (Fast DDS logs to stdout)
        self.log_path = log_path
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()
        self._next_id = 0

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except ValueError:
                self.other.append(line)
                continue
            self.events[event.pop("k")].append(event)

    def check_running(self) -> None:
        """Raise with the observer's output if it has exited."""
        if self.proc.poll() is not None:
            self.log.flush()
            raise RuntimeError(f"observer exited ({self.proc.returncode}):\n"
                               f"{''.join(self.other)[-2000:]}"
                               f"{self.log_path.read_text(errors='replace')[-2000:]}")

    def request(self, op: str, timeout: float = 20.0, **args: Any) -> Any:
        """Run ``op`` (a GraphClient method: set_parameters, ...) in the observer; its result."""
        self._next_id += 1
        ident = self._next_id
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"id": ident, "op": op, "args": args}) + "\n")
        self.proc.stdin.flush()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for reply in self.events["reply"]:
                if reply["id"] == ident:
                    if "error" in reply:
                        raise RuntimeError(f"observer {op}: {reply['error']}")
                    return reply["result"]
            self.check_running()
            time.sleep(0.01)
        raise TimeoutError(f"observer {op}: no reply within {timeout} s")

    def close(self) -> None:
        if self.proc.poll() is None and self.proc.stdin is not None:
            try:
                self.proc.stdin.close()  # EOF: the observer exits
                self.proc.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self.thread.join(timeout=2)
        self.log.close()
