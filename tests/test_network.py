"""DDS stays on the loopback interface in the tests (and the demo): not only discovery, every
UDP socket of a node is bound to 127.0.0.1 (or is the loopback-joined discovery multicast group).
Real node process; the sockets are read from /proc (what `ss -uanp` shows)."""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
from pathlib import Path

import pytest

from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, wait_until

pytestmark = pytest.mark.ros


def udp_sockets(pid: int) -> list[str]:
    """``address:port`` of every IPv4/IPv6 UDP socket the process holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table, family in (("udp", socket.AF_INET), ("udp6", socket.AF_INET6)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            addr_hex, port_hex = fields[1].split(":")
            raw = bytes.fromhex(addr_hex)
            # /proc writes each 32-bit word in host byte order
            words = struct.unpack(f"<{len(raw) // 4}I", raw)
            packed = struct.pack(f">{len(words)}I", *words)
            found.append(f"{socket.inet_ntop(family, packed)}:{int(port_hex, 16)}")
    return found


def test_node_sockets_are_bound_to_loopback_only(tmp_path, ros_env):
    with Graph() as graph, GraphClient() as client:
        node = graph.add(NodeProcess("trajectory_publisher", env=ros_env, log_dir=tmp_path))
        wait_until(lambda: client.get_parameters("trajectory_publisher", ["rate"],
                                                 timeout=30.0) == [50.0], 60.0, "node up", graph)
        sockets = udp_sockets(node.proc.pid)
    assert sockets, "no UDP sockets found (is the node using DDS over UDP at all?)"
    wrong = [s for s in sockets
             if not (ipaddress.ip_address(s.rsplit(":", 1)[0]).is_loopback
                     or ipaddress.ip_address(s.rsplit(":", 1)[0]).is_multicast)]
    assert not wrong, f"DDS sockets not on loopback: {wrong} (all: {sockets})"
