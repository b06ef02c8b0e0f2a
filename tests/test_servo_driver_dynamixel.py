"""servo_driver on the real dynamixel-sdk against the Protocol 2.0 emulator on a pty
(tests/_dynamixel_emulator.py): the node process opens the pty like a U2D2 adapter. A CRC error,
a timeout and a drive's hardware-error flag each become a fault: diagnostics ERROR naming it,
the drums held (current-based position mode at the present position), commands not applied."""

from __future__ import annotations

import time

import pytest
import yaml
from _dynamixel_emulator import SYNC_WRITE, DynamixelEmulator
from test_servo_driver import START, lifecycle_state, statuses, transition

from cdpr_ros.hardware.dynamixel_table import (
    ADDR_GOAL_CURRENT,
    ADDR_OPERATING_MODE,
    MODE_CURRENT,
    MODE_CURRENT_BASED_POSITION,
)
from cdpr_ros.orchestration.graph import NodeProcess, wait_until

pytestmark = pytest.mark.ros

IDS = (1, 2, 3, 4)


@pytest.fixture
def emulator():
    with DynamixelEmulator(IDS) as emu:
        yield emu


def modes(emu: DynamixelEmulator) -> list[int]:
    return [emu.get(i, ADDR_OPERATING_MODE, 1) for i in IDS]


def test_bus_faults_hold_the_drums_and_report(graph, client, emulator, tmp_path):
    from cdpr_msgs.msg import CableForces
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC

    config = tmp_path / "servo_bus.yaml"
    # replies awaited 202 ms: the emulator is a thread of this (busy) test process
    config.write_text(yaml.safe_dump({"port": emulator.port, "ids": list(IDS),
                                      "current_limit": 1.0, "latency_timer_ms": 100.0}))
    diagnostics = client.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=200))
    driver = graph.add(NodeProcess("servo_driver", params={
        "bus": "dynamixel", "bus_config": str(config), "initial_position": START,
        "state_rate": 20.0, "command_timeout": 5.0}, log_dir=graph.log_dir, env=graph.env))
    wait_until(lambda: _answers(client), 30, "servo_driver's services", graph)
    assert transition(client, "configure") and transition(client, "activate")
    assert lifecycle_state(client) == "active"
    assert modes(emulator) == [MODE_CURRENT_BASED_POSITION] * 4  # held until a command

    # a command releases the hold: current control with the goal currents written
    commands = client.publisher(CableForces, COMMAND_TOPIC, COMMAND_QOS)

    def send(tensions: list[float]) -> None:
        msg = CableForces(controller="test", tensions=tensions)
        msg.header.stamp = client.node.get_clock().now().to_msg()
        commands.publish(msg)

    wait_until(lambda: client.node.count_subscribers(f"/{COMMAND_TOPIC}") > 0, 10,
               "the driver's command reader", graph)
    deadline = time.monotonic() + 10
    while modes(emulator) != [MODE_CURRENT] * 4 and time.monotonic() < deadline:
        send([5.0, 5.0, 5.0, 5.0])
        time.sleep(0.05)
    assert modes(emulator) == [MODE_CURRENT] * 4
    assert all(emulator.get(i, ADDR_GOAL_CURRENT, 2, signed=True) > 0 for i in IDS)

    for inject, words in ((lambda: emulator.corrupt_next_reply(3), "CRC"),
                          (lambda: emulator.drop_next_reply(2), "timeout"),
                          (lambda: emulator.set_hardware_error(4, 0x04), "overheating")):
        since = time.monotonic()
        inject()

        def faulted(since=since, words=words) -> bool:
            return any(t > since and any(
                st.name == "cdpr/servo_driver" and st.level[0] == 2 and words in st.message
                for st in m.status) for t, m in list(diagnostics))

        wait_until(faulted, 10, f"a fault naming {words!r}", graph)
        wait_until(lambda: modes(emulator) == [MODE_CURRENT_BASED_POSITION] * 4, 5,
                   "the drums held", graph)
        before = emulator.count(SYNC_WRITE)
        send([6.0, 6.0, 6.0, 6.0])
        time.sleep(0.3)
        assert modes(emulator) == [MODE_CURRENT_BASED_POSITION] * 4  # still held
        assert emulator.count(SYNC_WRITE) == before, driver.log()  # the command was not applied
        if words == "overheating":
            emulator.set_hardware_error(4, 0)
        ok, message = client.trigger("/servo_driver/reset_estop")
        assert ok and "servo bus" in message, message
        deadline = time.monotonic() + 10
        while modes(emulator) != [MODE_CURRENT] * 4 and time.monotonic() < deadline:
            send([5.0, 5.0, 5.0, 5.0])  # a fresh command after the reset drives again
            time.sleep(0.05)
        assert modes(emulator) == [MODE_CURRENT] * 4, (words, driver.log())
    counts = statuses(diagnostics)[-1]
    assert int(counts["bus_errors"]) >= 3
    assert driver.running
    log = driver.log()
    assert "CRC" in log and "timeout" in log and "holding" in log


def _answers(client) -> bool:
    try:
        return lifecycle_state(client) != ""
    except TimeoutError:
        return False
