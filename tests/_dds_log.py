"""Fast DDS's own log lines in a node's output, told apart from the node's.

A node's output is the node's lines and, now and then, one of Fast DDS's: when a participant
starts where a hard-killed process left its shared-memory port locked in /dev/shm (the tests
kill -9 nodes on purpose), Fast DDS logs
``[RTPS_TRANSPORT_SHM Error] Failed init_port fastrtps_port<N>: open_and_lock_file failed ->
Function open_port_internal`` and takes another port (a fresh-clone CI run printed it once
before a bag_recorder's one error line). Tests that count a node's lines drop exactly that
line, nothing else."""

from __future__ import annotations

import re

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
SHM_PORT_LOCKED = re.compile(
    r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+ \[RTPS_TRANSPORT_SHM Error\] Failed init_port "
    r"fastrtps_port\d+: open_and_lock_file failed -> Function open_port_internal$")


def node_lines(text: str) -> list[str]:
    """The non-blank lines of ``text`` less Fast DDS's locked-port line."""
    return [line for line in text.splitlines()
            if line.strip() and not SHM_PORT_LOCKED.match(_ANSI.sub("", line).strip())]
