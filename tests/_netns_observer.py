"""Observer half of tests/test_two_hosts.py: a GraphClient inside a network namespace (run as a
subprocess through ``ip netns exec``; tests/_netns.py's ``Observer`` drives it).

Prints one JSON line per message received, with ``t`` = time.monotonic() at receipt:
``{"k": "state", "t", "s": stamp ns, "p": [x, y, z], "v": [vx, vy, vz]}``, ``{"k": "cmd", "t",
"s"}``, ``{"k": "sp", "t", "s", "p"}`` and ``{"k": "diag", "t", "level", "values"}`` (the
``cdpr/sim_node`` status). Reads JSON requests from stdin, ``{"id", "op", "args"}`` with ``op``
a GraphClient method (``set_parameters``, ``get_parameters``, ``trigger``), and answers
``{"k": "reply", "id", "result"}`` (or ``"error"``). Exits at EOF on stdin.
"""

from __future__ import annotations

import json
import sys
import threading
import time

from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy

from cdpr_ros.orchestration.graph import GraphClient
from cdpr_ros.ros.contract import COMMAND_TOPIC, SETPOINT_TOPIC, STATE_TOPIC
from cdpr_ros.ros.conversions import stamp_to_ns

DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
OPS = ("set_parameters", "get_parameters", "trigger", "count_publishers", "node_names")
out_lock = threading.Lock()


def emit(event: dict) -> None:
    with out_lock:
        sys.stdout.write(json.dumps(event) + "\n")
        sys.stdout.flush()


def state(t: float, m: EndEffectorState) -> dict:
    return {"k": "state", "t": t, "s": stamp_to_ns(m.header.stamp),
            "p": [m.position.x, m.position.y, m.position.z],
            "v": [m.velocity.x, m.velocity.y, m.velocity.z]}


def diag(t: float, m: DiagnosticArray) -> dict | None:
    for status in m.status:
        if status.name == "cdpr/sim_node":
            level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
            return {"k": "diag", "t": t, "level": level,
                    "values": {kv.key: kv.value for kv in status.values}}
    return None


def serve(client: GraphClient) -> None:
    """Answer requests from stdin until EOF."""
    for line in sys.stdin:
        request = json.loads(line)
        reply: dict = {"k": "reply", "id": request["id"]}
        try:
            if request["op"] not in OPS:
                raise ValueError(f"unknown op {request['op']!r}; expected one of {OPS}")
            args = dict(request["args"])
            if "service_timeout" in args:  # the GraphClient call's own wait for the service
                args["timeout"] = args.pop("service_timeout")
            if request["op"] == "count_publishers":  # the observer's own view of a topic
                reply["result"] = client.node.count_publishers(args["topic"])
            elif request["op"] == "node_names":  # the nodes the observer has discovered
                reply["result"] = sorted(client.node.get_node_names())
            else:
                reply["result"] = getattr(client, request["op"])(**args)
        except Exception as exc:  # the test sees the reason
            reply["error"] = f"{type(exc).__name__}: {exc}"
        emit(reply)


def main() -> int:
    with GraphClient("netns_observer") as client:
        streams = [
            (client.collect(EndEffectorState, STATE_TOPIC, DEEP), state),
            (client.collect(CableForces, COMMAND_TOPIC, DEEP),
             lambda t, m: {"k": "cmd", "t": t, "s": stamp_to_ns(m.header.stamp)}),
            (client.collect(TrajectorySetpoint, SETPOINT_TOPIC, DEEP),
             lambda t, m: {"k": "sp", "t": t, "s": stamp_to_ns(m.header.stamp),
                           "p": [m.position.x, m.position.y, m.position.z],
                           "trajectory": m.trajectory, "index": m.index}),
            (client.collect(DiagnosticArray, "/diagnostics", DEEP), diag),
        ]
        server = threading.Thread(target=serve, args=(client,), daemon=True)
        server.start()
        done = [0] * len(streams)
        while server.is_alive():
            for i, (bucket, convert) in enumerate(streams):
                with client.lock:
                    new = bucket[done[i]:]
                done[i] += len(new)
                for t, msg in new:
                    event = convert(t, msg)
                    if event is not None:
                        emit(event)
            time.sleep(0.01)
    return 0


if __name__ == "__main__":
    sys.exit(main())
