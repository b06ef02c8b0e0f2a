"""Publisher half of tests/test_packaging.py's cross-process check (run as a subprocess).

Usage: python tests/_pubsub_helper.py '<json>'  where the JSON holds the field values of one
EndEffectorState ("state"), one CableForces ("forces") and one TrajectorySetpoint ("setpoint").
Publishes all three on /test/state, /test/forces, /test/setpoint at 20 Hz until SIGINT/SIGTERM or
`duration` seconds. Prints "ready" once its publishers exist.
"""

from __future__ import annotations

import json
import signal
import sys
import time


def build_messages(values: dict):
    from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint

    s = values['state']
    state = EndEffectorState()
    state.header.stamp.sec, state.header.stamp.nanosec = s['stamp']
    state.header.frame_id = s['frame_id']
    state.position.x, state.position.y, state.position.z = s['position']
    state.velocity.x, state.velocity.y, state.velocity.z = s['velocity']
    state.cable_lengths = s['cable_lengths']
    state.tensions = s['tensions']

    f = values['forces']
    forces = CableForces()
    forces.header.stamp.sec, forces.header.stamp.nanosec = f['stamp']
    forces.tensions = f['tensions']
    forces.controller = f['controller']

    p = values['setpoint']
    sp = TrajectorySetpoint()
    sp.position.x, sp.position.y, sp.position.z = p['position']
    sp.velocity.x, sp.velocity.y, sp.velocity.z = p['velocity']
    sp.acceleration.x, sp.acceleration.y, sp.acceleration.z = p['acceleration']
    sp.trajectory = p['trajectory']
    sp.index = p['index']
    sp.segment = p['segment']
    sp.final = p['final']
    return state, forces, sp


def main() -> int:
    values = json.loads(sys.argv[1])
    duration = float(values.get('duration', 30.0))

    import rclpy
    from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions

    stop = False

    def _stop(*_):
        nonlocal stop
        stop = True

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    node = rclpy.create_node('cdpr_msgs_test_publisher')
    qos = QoSProfile(depth=10)
    pubs = [
        node.create_publisher(EndEffectorState, '/test/state', qos),
        node.create_publisher(CableForces, '/test/forces', qos),
        node.create_publisher(TrajectorySetpoint, '/test/setpoint', qos),
    ]
    msgs = build_messages(values)
    print('ready', flush=True)
    deadline = time.monotonic() + duration
    while not stop and time.monotonic() < deadline:
        for pub, msg in zip(pubs, msgs, strict=True):
            pub.publish(msg)
        time.sleep(0.05)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
