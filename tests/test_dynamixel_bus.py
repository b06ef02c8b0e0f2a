"""DynamixelBus with the real dynamixel-sdk packet code against the Protocol 2.0 emulator on a
pseudo-terminal (tests/_dynamixel_emulator.py)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from _dynamixel_emulator import PING, READ, SYNC_READ, SYNC_WRITE, WRITE, DynamixelEmulator

from cdpr_ros.hardware import timing
from cdpr_ros.hardware.drum import Drum
from cdpr_ros.hardware.dynamixel_bus import DynamixelBus
from cdpr_ros.hardware.dynamixel_config import DynamixelConfig, load_config
from cdpr_ros.hardware.dynamixel_table import (
    CURRENT_UNIT,
    MODE_CURRENT,
    MODE_CURRENT_BASED_POSITION,
    MODELS,
)
from cdpr_ros.hardware.servo import Fault, ServoBusError

REPO = Path(__file__).resolve().parents[1]
IDS = (1, 2, 3, 4)
KT = MODELS["XM430-W350"].torque_constant


@pytest.fixture
def emulator():
    with DynamixelEmulator(IDS) as emu:
        yield emu


def make_bus(emu: DynamixelEmulator, **kwargs) -> DynamixelBus:
    kwargs.setdefault("current_limit", 1.0)
    # Replies are awaited 202 ms, not the SDK's 34: the emulator is a thread of this process
    # and a loaded CI machine can keep it from running for longer than 34 ms.
    kwargs.setdefault("latency_timer_ms", 100.0)
    return DynamixelBus(DynamixelConfig(port=emu.port, ids=IDS, **kwargs))


@pytest.fixture
def bus(emulator):
    bus = make_bus(emulator)
    bus.open()
    yield bus
    bus.close()


def table(emu: DynamixelEmulator, address: int, size: int, signed: bool = False) -> list[int]:
    return [emu.get(i, address, size, signed) for i in IDS]


def all_packets(emu: DynamixelEmulator) -> int:
    return sum(emu.instructions.values())


# -- open ----------------------------------------------------------------------------------

def test_open_pings_every_drive_and_selects_current_control(emulator):
    assert table(emulator, 11, 1) == [3] * 4  # the factory default: position control
    assert table(emulator, 9, 1) == [250] * 4  # factory Return Delay Time, 500 us
    bus = make_bus(emulator)
    bus.open()
    assert [emulator.instructions[(PING, i)] for i in IDS] == [1, 1, 1, 1]
    assert table(emulator, 11, 1) == [MODE_CURRENT] * 4
    assert table(emulator, 64, 1) == [0] * 4  # torque off
    assert table(emulator, 9, 1) == [0] * 4
    assert table(emulator, 102, 2) == [0] * 4
    assert bus.model_numbers == dict.fromkeys(IDS, 1020)
    assert bus.is_open and not bus.enabled and not bus.holding
    bus.close()


def test_open_names_the_drive_that_does_not_answer():
    with DynamixelEmulator((1, 2, 3)) as emu:
        bus = make_bus(emu)
        with pytest.raises(ServoBusError, match=r"drive 4: ping .*no reply \(timeout\)") as info:
            bus.open()
        assert info.value.fault is Fault.COMMUNICATION and info.value.drive_id == 4
        assert not bus.is_open


def test_open_checks_the_model():
    with DynamixelEmulator(IDS, model_number=1120) as emu:
        with pytest.raises(ServoBusError, match=r"drive 1: model number 1120, the config "
                                                r"says XM430-W350 \(1020\)") as info:
            make_bus(emu).open()
        assert info.value.fault is Fault.CONFIGURATION


def test_open_refuses_a_current_limit_above_the_drives():
    with DynamixelEmulator(IDS, current_limit=100) as emu:  # 0.269 A
        with pytest.raises(ServoBusError, match=r"drive 1: its Current Limit\(38\) is 0.269 A"
                           ) as info:
            make_bus(emu, current_limit=0.5).open()
        assert info.value.fault is Fault.CONFIGURATION


def test_open_names_a_missing_port(tmp_path):
    bus = DynamixelBus(DynamixelConfig(port=str(tmp_path / "ttyUSB9"), ids=IDS,
                                       current_limit=1.0))
    with pytest.raises(ServoBusError, match="cannot open serial port .*ttyUSB9") as info:
        bus.open()
    assert info.value.fault is Fault.COMMUNICATION


# -- torque and the control cycle ----------------------------------------------------------

def test_enable_and_disable(bus, emulator):
    with pytest.raises(ServoBusError) as info:
        bus.write_torques(np.zeros(4))
    assert info.value.fault is Fault.NOT_ENABLED
    bus.enable(True)
    assert table(emulator, 64, 1) == [1] * 4 and bus.enabled
    assert table(emulator, 102, 2) == [0] * 4  # zero torque until the first write
    bus.enable(False)
    assert table(emulator, 64, 1) == [0] * 4 and not bus.enabled


def test_sync_write_of_currents_is_one_packet_with_the_right_values(bus, emulator):
    bus.enable(True)
    torques = np.array([0.5, -0.25, 0.0, 10.0])  # N m at the drum; the last beyond the limit
    before, writes = all_packets(emulator), emulator.count(SYNC_WRITE)
    bus.write_torques(torques)
    bus.read()  # a barrier: the write has no reply, the read's reply comes after it is handled
    assert all_packets(emulator) - before == 2 and emulator.count(SYNC_WRITE) - writes == 1
    limit = int(1.0 / CURRENT_UNIT)  # current_limit 1 A -> 371 counts
    expected = [round(0.5 / KT / CURRENT_UNIT), round(-0.25 / KT / CURRENT_UNIT), 0, limit]
    assert table(emulator, 102, 2, signed=True) == expected
    assert expected[:2] == [104, -52]
    with pytest.raises(ValueError, match="expected 4 torques"):
        bus.write_torques(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        bus.write_torques(np.array([0.0, math.inf, 0.0, 0.0]))


def test_sync_read_is_one_packet_in_si_units(bus, emulator):
    # Multi-turn and negative counts; -131073 = bytes FF FF FD FF, which the status packet
    # must byte-stuff (and the SDK un-stuff).
    positions = [3 * 4096 + 1024, -131073, 0, -1]
    velocities = [10, -5, 0, 1]
    currents = [100, -200, 0, 1193]
    for i, p, v, c in zip(IDS, positions, velocities, currents, strict=True):
        emulator.set_present(i, position=p, velocity=v, current=c)
    before, reads = all_packets(emulator), emulator.count(SYNC_READ)
    reading = bus.read()
    assert all_packets(emulator) - before == 1 and emulator.count(SYNC_READ) - reads == 1
    assert reading.angles == pytest.approx(np.array(positions) * 2 * math.pi / 4096, abs=1e-12)
    assert reading.angles[0] == pytest.approx(3.25 * 2 * math.pi)
    rpm = np.array(velocities) * 0.229
    assert reading.velocities == pytest.approx(rpm * 2 * math.pi / 60, abs=1e-12)
    assert reading.currents == pytest.approx(np.array(currents) * 2.69e-3, abs=1e-12)
    assert reading.torques == pytest.approx(reading.currents * KT)
    assert reading.sample_ns <= reading.stamp_ns and reading.healthy


def test_a_crc_error_raises_a_communication_fault_naming_the_drive(bus, emulator):
    emulator.corrupt_next_reply(3)
    with pytest.raises(ServoBusError, match=r"drive 3: sync read .*CRC error") as info:
        bus.read()
    assert info.value.fault is Fault.COMMUNICATION and info.value.drive_id == 3
    assert bus.read().healthy  # the bus recovers on the next transaction


def test_a_timeout_raises_a_communication_fault_naming_the_drive(bus, emulator):
    emulator.drop_next_reply(2)
    with pytest.raises(ServoBusError, match=r"drive 2: sync read .*no reply \(timeout\)") as info:
        bus.read()
    assert info.value.fault is Fault.COMMUNICATION and info.value.drive_id == 2
    assert bus.read().healthy


def test_a_hardware_error_flag_appears_in_the_faults(bus, emulator):
    bus.enable(True)
    emulator.set_hardware_error(3, 0x24)  # overload + overheating: the drive shuts down
    reading = bus.read()  # no exception: the bus still talks
    assert reading.faults == ("drive 3: hardware error 0x24 (overheating, overload)",)
    assert emulator.get(3, 64, 1) == 0
    bus.enable(False)
    with pytest.raises(ServoBusError, match=r"drive 3: torque on did not take .*overload"
                       ) as info:
        bus.enable(True)  # a shut-down drive refuses torque until it is rebooted
    assert info.value.fault is Fault.HARDWARE and info.value.drive_id == 3


def test_hold_locks_the_drums_in_position_mode_and_release_returns(bus, emulator):
    positions = [5000, -7000, 12, 4096 * 40]
    for i, p in zip(IDS, positions, strict=True):
        emulator.set_present(i, position=p)
    bus.enable(True)
    bus.write_torques(np.full(4, 0.3))
    bus.hold()
    bus.enable(True)  # nothing changes while holding
    assert bus.holding and bus.enabled
    assert table(emulator, 11, 1) == [MODE_CURRENT_BASED_POSITION] * 4
    assert table(emulator, 116, 4, signed=True) == positions
    assert table(emulator, 102, 2) == [int(1.0 / CURRENT_UNIT)] * 4  # the hold's current limit
    assert table(emulator, 64, 1) == [1] * 4
    with pytest.raises(ServoBusError) as info:
        bus.write_torques(np.zeros(4))
    assert info.value.fault is Fault.HOLDING
    bus.release(np.full(4, 0.2))
    assert not bus.holding and bus.enabled
    assert table(emulator, 11, 1) == [MODE_CURRENT] * 4
    assert table(emulator, 102, 2) == [round(0.2 / KT / CURRENT_UNIT)] * 4
    assert table(emulator, 64, 1) == [1] * 4


def test_close_holds_a_torque_controlled_bus(emulator):
    bus = make_bus(emulator)
    bus.open()
    bus.enable(True)
    bus.close()
    assert not bus.is_open
    assert table(emulator, 11, 1) == [MODE_CURRENT_BASED_POSITION] * 4
    assert table(emulator, 64, 1) == [1] * 4
    bus.close()  # idempotent
    with pytest.raises(ServoBusError) as info:
        bus.read()
    assert info.value.fault is Fault.NOT_OPEN


def test_single_item_writes_and_reads_are_confirmed(bus, emulator):
    """open() uses WRITE and READ with status replies (checked), not fire-and-forget."""
    assert emulator.count(WRITE) >= 4 * 3 and emulator.count(READ) >= 4


# -- config --------------------------------------------------------------------------------

def test_the_shipped_config_loads():
    cfg = load_config()
    assert cfg.ids == (1, 2, 3, 4) and cfg.model == "XM430-W350"
    assert cfg.drums == (Drum(0.05, 1),) * 4
    assert cfg.current_limit * cfg.kt / 0.05 > 15.0  # the limit leaves the 15 N tensions
    assert cfg.hold_limit > 0


@pytest.mark.parametrize(("text", "match"), [
    ("port: /dev/ttyUSB0\n", r"missing required field\(s\) \['ids', 'current_limit'\]"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\nbaud: 1\n", r"unknown keys \['baud'\]"),
    ("port: /dev/x\nids: [1, 1]\ncurrent_limit: 0.5\n", "'ids' must be distinct"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 9.0\n", r"'current_limit' must be a current"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\nbaudrate: 4500000\n", "'baudrate'"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\nmodel: XL320\n", "'model' must be"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\ndirections: [1]\n", "one entry per drive"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\ndirections: [1, 0]\n",
     r"cable 2 .*drum direction"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\nreturn_delay_us: 3\n", "return_delay_us"),
    ("port: /dev/x\nids: [1, 2]\ncurrent_limit: 0.5\nlatency_timer_ms: 0\n", "latency_timer_ms"),
    ("port: [\n", "not valid YAML"),
])
def test_config_errors_name_the_file_and_field(tmp_path, text, match):
    path = tmp_path / "bus.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_config(path)
    assert str(path) in str(info.value)
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_config(tmp_path / "nope.yaml")


# -- the docs' timing figures -------------------------------------------------------------

def test_timing_results_are_current_and_quoted_by_the_readme():
    rows = json.loads((REPO / "results" / "servo_bus_timing.json").read_text())["rows"]
    assert rows == timing.table(), "stale: run .venv/bin/python -m cdpr_ros.hardware.timing"
    readme = (REPO / "docs" / "contract.md").read_text()
    section = readme.split("### Servo bus", 1)[1].split("\n## ", 1)[0]
    quoted = set(re.findall(r"(\d+(?:\.\d+)?) us", section))
    produced = {f"{r[k]:g}" for r in rows for k in ("write_us", "read_us", "cycle_us")}
    assert quoted and quoted <= produced, quoted - produced
