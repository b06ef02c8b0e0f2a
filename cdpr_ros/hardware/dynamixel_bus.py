"""Dynamixel X-series drives (XM430 / XM540) in current control, through ``dynamixel-sdk``.

Protocol 2.0 on one RS-485 (or TTL) bus. Each control-cycle direction is one bus transaction:
a GroupSyncWrite of Goal Current (102, 2 bytes) to every drive, and a sync read of the
contiguous block Present Current (126, 2) + Present Velocity (128, 4) + Present Position
(132, 4), 10 bytes per drive (the control table: :mod:`cdpr_ros.hardware.dynamixel_table`;
the bus's settings: :mod:`cdpr_ros.hardware.dynamixel_config`).

Torque -> current by the configured torque constant (N m/A at the output shaft, i.e. at the
drum), clipped to ``current_limit``. The hold (brake) is current-based position control
(mode 5) with Goal Position = the present position and Goal Current = ``hold_current`` as the
limit: the drums stay where they are against the load. Operating Mode is an EEPROM item, so
switching needs torque off for the few ms between the two modes and writes the drive's
EEPROM: holds are events (faults, deactivate), not a per-cycle action.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import dynamixel_sdk as sdk
import numpy as np
import serial

from cdpr_ros.hardware.drum import drums_for
from cdpr_ros.hardware.dynamixel_config import DynamixelConfig
from cdpr_ros.hardware.dynamixel_table import (
    ADDR_CURRENT_LIMIT,
    ADDR_GOAL_CURRENT,
    ADDR_GOAL_POSITION,
    ADDR_HARDWARE_ERROR_STATUS,
    ADDR_OPERATING_MODE,
    ADDR_PRESENT_POSITION,
    ADDR_RETURN_DELAY_TIME,
    ADDR_TORQUE_ENABLE,
    ALERT_BIT,
    CURRENT_UNIT,
    GOAL_POSITION_LIMIT,
    MODE_CURRENT,
    MODE_CURRENT_BASED_POSITION,
    POSITION_UNIT,
    PRESENT_BLOCK,
    PROTOCOL_VERSION,
    RETURN_DELAY_UNIT_US,
    VELOCITY_UNIT,
    describe_hardware_error,
    from_le,
    le_bytes,
    signed,
)
from cdpr_ros.hardware.servo import Fault, ServoBus, ServoBusError, ServoReading


class _PortHandler(sdk.PortHandler):
    """The SDK's port with the reply timeout's latency term configurable (the SDK fixes it at
    its module constant LATENCY_TIMER, 16 ms)."""

    def __init__(self, port_name: str, latency_timer_ms: float) -> None:
        super().__init__(port_name)
        self.latency_timer_ms = latency_timer_ms

    def setPacketTimeout(self, packet_length: int) -> None:
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (self.tx_time_per_byte * packet_length
                               + 2.0 * self.latency_timer_ms + 2.0)


class DynamixelBus(ServoBus):
    """The X-series drives of ``config`` on one serial port (see the module docstring).

    Each :class:`ServoBusError` names the drive id; a communication failure's message says
    whether the drive did not answer (timeout) or answered garbage (CRC / corrupt packet).
    """

    SETTLE_S = 0.002
    """After a failed transaction: wait this long for late bytes, then flush the input."""

    def __init__(self, config: DynamixelConfig) -> None:
        super().__init__(len(config.ids))
        self.config = config
        self.ids = config.ids
        self._drums = drums_for(len(config.ids), config.drums)
        self._kt = config.kt
        self._limit_counts = int(config.current_limit / CURRENT_UNIT)
        self._hold_counts = int(config.hold_limit / CURRENT_UNIT)
        self._port: sdk.PortHandler | None = None
        self._ph = sdk.PacketHandler(PROTOCOL_VERSION)
        self._goal_current: sdk.GroupSyncWrite | None = None
        self._present: sdk.GroupSyncRead | None = None
        self.model_numbers: dict[int, int] = {}

    # -- errors ----------------------------------------------------------------------------

    def _comm_error(self, result: int, drive_id: int | None, what: str) -> ServoBusError:
        if result == sdk.COMM_RX_TIMEOUT:
            reason = "no reply (timeout)"
        elif result == sdk.COMM_RX_CORRUPT:
            reason = "corrupt reply (CRC error or garbled packet)"
        else:
            reason = self._ph.getTxRxResult(result) or f"communication result {result}"
        who = f"drive {drive_id}" if drive_id is not None else f"bus {self.config.port}"
        self._settle()
        return ServoBusError(f"{who}: {what}: {reason}", Fault.COMMUNICATION, drive_id)

    def _settle(self) -> None:
        if self._port is not None and self._port.is_open:
            time.sleep(self.SETTLE_S)
            self._port.is_using = False
            self._port.clearPort()

    def _checked(self, result: int, error: int, drive_id: int, what: str) -> None:
        """Raise for a failed single-drive transaction (communication, refusal, alert)."""
        if result != sdk.COMM_SUCCESS:
            raise self._comm_error(result, drive_id, what)
        if error & ~ALERT_BIT & 0xFF:
            raise ServoBusError(f"drive {drive_id}: {what}: refused: "
                                f"{self._ph.getRxPacketError(error)}", Fault.CONFIGURATION,
                                drive_id)
        if error & ALERT_BIT:
            raise ServoBusError(f"drive {drive_id}: {what}: hardware error "
                                f"{self._hardware_error(drive_id)} (reboot the drive)",
                                Fault.HARDWARE, drive_id)

    def _hardware_error(self, drive_id: int) -> str:
        assert self._port is not None
        flags, result, _ = self._ph.read1ByteTxRx(self._port, drive_id,
                                                  ADDR_HARDWARE_ERROR_STATUS)
        if result != sdk.COMM_SUCCESS:
            self._settle()
            return "(Hardware Error Status unreadable)"
        return describe_hardware_error(flags)

    # -- transactions ----------------------------------------------------------------------

    def _write(self, drive_id: int, address: int, size: int, value: int, what: str) -> None:
        assert self._port is not None
        result, error = self._ph.writeTxRx(self._port, drive_id, address, size,
                                           le_bytes(value, size))
        self._checked(result, error, drive_id, what)

    def _read(self, drive_id: int, address: int, size: int, what: str) -> int:
        assert self._port is not None
        data, result, error = self._ph.readTxRx(self._port, drive_id, address, size)
        self._checked(result, error, drive_id, what)
        return from_le(data)

    def _sync_write(self, address: int, size: int, values: Sequence[int], what: str,
                    group: sdk.GroupSyncWrite | None = None) -> None:
        """One SYNC_WRITE of ``values`` (cable order) to every drive (no reply)."""
        assert self._port is not None
        if group is None:
            group = sdk.GroupSyncWrite(self._port, self._ph, address, size)
            for drive_id, value in zip(self.ids, values, strict=True):
                group.addParam(drive_id, le_bytes(value, size))
        else:
            for drive_id, value in zip(self.ids, values, strict=True):
                group.changeParam(drive_id, le_bytes(value, size))
        result = group.txPacket()
        if result != sdk.COMM_SUCCESS:
            raise self._comm_error(result, None, what)

    def _sync_read(self, group: sdk.GroupSyncRead, size: int,
                   what: str) -> tuple[list[list[int]], list[tuple[int, int]]]:
        """One SYNC_READ: each drive's data and the (id, error byte) of those that flagged one.

        The status packets are received with the packet handler's ``readRx`` rather than
        ``GroupSyncRead.rxPacket``, which drops each packet's error byte (the alert bit).
        """
        assert self._port is not None
        result = group.txPacket()
        if result != sdk.COMM_SUCCESS:
            raise self._comm_error(result, None, what)
        data: list[list[int]] = []
        flagged: list[tuple[int, int]] = []
        for drive_id in self.ids:
            values, result, error = self._ph.readRx(self._port, drive_id, size)
            if result != sdk.COMM_SUCCESS:
                raise self._comm_error(result, drive_id, what)
            data.append(list(values))
            if error:
                flagged.append((drive_id, error))
        return data, flagged

    def _sync_read_item(self, address: int, size: int, what: str) -> list[int]:
        assert self._port is not None
        group = sdk.GroupSyncRead(self._port, self._ph, address, size)
        for drive_id in self.ids:
            group.addParam(drive_id)
        data, _ = self._sync_read(group, size, what)
        return [from_le(d) for d in data]

    def _verify(self, address: int, expected: int, what: str, fault: Fault) -> None:
        values = self._sync_read_item(address, 1, f"check {what}")
        for drive_id, value in zip(self.ids, values, strict=True):
            if value != expected:
                hint = ""
                if address == ADDR_TORQUE_ENABLE and expected == 1:
                    hint = f"; hardware error {self._hardware_error(drive_id)}"
                raise ServoBusError(f"drive {drive_id}: {what} did not take (reads {value}, "
                                    f"expected {expected}{hint})", fault, drive_id)

    def _set_torque(self, on: bool) -> None:
        self._sync_write(ADDR_TORQUE_ENABLE, 1, [int(on)] * self.n_drives,
                         f"torque {'on' if on else 'off'}")
        self._verify(ADDR_TORQUE_ENABLE, int(on), f"torque {'on' if on else 'off'}",
                     Fault.HARDWARE if on else Fault.COMMUNICATION)

    def _set_mode(self, mode: int) -> None:
        self._sync_write(ADDR_OPERATING_MODE, 1, [mode] * self.n_drives, f"operating mode {mode}")
        self._verify(ADDR_OPERATING_MODE, mode, f"operating mode {mode}", Fault.CONFIGURATION)

    def current_counts(self, torques: np.ndarray) -> list[int]:
        """Goal Current counts for drum ``torques`` (N m), clipped to ``current_limit``."""
        counts = np.rint(np.asarray(torques, dtype=np.float64) / self._kt / CURRENT_UNIT)
        counts = np.clip(counts, -self._limit_counts, self._limit_counts)
        return [int(c) for c in counts]

    # -- ServoBus --------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port, ping every drive (model checked), check its Current Limit(38), torque
        off, Return Delay Time, Operating Mode 0 (current), Goal Current 0."""
        if self.is_open:
            return
        cfg = self.config
        port = _PortHandler(cfg.port, float(cfg.latency_timer_ms))
        try:
            opened = port.openPort()
        except (OSError, serial.SerialException) as exc:
            raise ServoBusError(f"cannot open serial port {cfg.port}: {exc}",
                                Fault.COMMUNICATION) from exc
        if not opened or not port.setBaudRate(cfg.baudrate):
            raise ServoBusError(f"serial port {cfg.port}: cannot set {cfg.baudrate} baud",
                                Fault.COMMUNICATION)
        self._port = port
        try:
            self._configure_drives()
        except BaseException:
            port.closePort()
            self._port = None
            raise
        self._goal_current = sdk.GroupSyncWrite(port, self._ph, ADDR_GOAL_CURRENT, 2)
        self._present = sdk.GroupSyncRead(port, self._ph, *PRESENT_BLOCK)
        for drive_id in self.ids:
            self._goal_current.addParam(drive_id, le_bytes(0, 2))
            self._present.addParam(drive_id)
        self.is_open = True
        self.enabled = self.holding = False

    def _configure_drives(self) -> None:
        cfg = self.config
        assert self._port is not None
        for drive_id in self.ids:
            model_number, result, error = self._ph.ping(self._port, drive_id)
            if result != sdk.COMM_SUCCESS:
                raise self._comm_error(result, drive_id, f"ping on {cfg.port} at "
                                       f"{cfg.baudrate} baud")
            self._checked(result, error, drive_id, "ping")
            if model_number != cfg.dxl_model.model_number:
                raise ServoBusError(
                    f"drive {drive_id}: model number {model_number}, the config says "
                    f"{cfg.model} ({cfg.dxl_model.model_number})", Fault.CONFIGURATION, drive_id)
            self.model_numbers[drive_id] = model_number
        for drive_id in self.ids:
            self._write(drive_id, ADDR_TORQUE_ENABLE, 1, 0, "torque off")
            drive_limit = self._read(drive_id, ADDR_CURRENT_LIMIT, 2, "read Current Limit(38)")
            if max(self._limit_counts, self._hold_counts) > drive_limit:
                raise ServoBusError(
                    f"drive {drive_id}: its Current Limit(38) is {drive_limit * CURRENT_UNIT:.3f}"
                    f" A, below the configured current_limit/hold_current "
                    f"{max(cfg.current_limit, cfg.hold_limit):.3f} A", Fault.CONFIGURATION,
                    drive_id)
            if cfg.return_delay_us is not None:
                delay = cfg.return_delay_us // RETURN_DELAY_UNIT_US
                if self._read(drive_id, ADDR_RETURN_DELAY_TIME, 1, "read Return Delay Time") \
                        != delay:
                    self._write(drive_id, ADDR_RETURN_DELAY_TIME, 1, delay,
                                "set Return Delay Time")
            self._write(drive_id, ADDR_OPERATING_MODE, 1, MODE_CURRENT,
                        "set Operating Mode 0 (current control)")
            self._write(drive_id, ADDR_GOAL_CURRENT, 2, 0, "set Goal Current 0")

    def close(self) -> None:
        if self._port is None:
            return
        try:
            if self.is_open and self.enabled and not self.holding:
                self.hold()
        except ServoBusError:
            pass
        finally:
            self._port.closePort()
            self._port = None
            self.is_open = False

    def enable(self, on: bool) -> None:
        self._check_open()
        if on:
            if self.holding:
                return  # torque is on already, the drums held
            self._sync_write(ADDR_GOAL_CURRENT, 2, [0] * self.n_drives, "zero Goal Current")
            self._set_torque(True)
            self.enabled = True
        else:
            self._set_torque(False)
            self.enabled = False
            if self.holding:
                self._set_mode(MODE_CURRENT)
                self.holding = False

    def write_torques(self, torques: np.ndarray) -> None:
        counts = self.current_counts(self._check_torques(torques))
        self._check_can_write()
        self._sync_write(ADDR_GOAL_CURRENT, 2, counts, "sync write Goal Current",
                         self._goal_current)

    def read(self) -> ServoReading:
        self._check_open()
        assert self._present is not None
        sample_ns = time.monotonic_ns()
        data, flagged = self._sync_read(self._present, PRESENT_BLOCK[1],
                                        "sync read present current/velocity/position")
        stamp_ns = time.monotonic_ns()
        raw = np.array([[signed(from_le(d[0:2]), 16), signed(from_le(d[2:6]), 32),
                         signed(from_le(d[6:10]), 32)] for d in data], dtype=np.float64)
        currents = raw[:, 0] * CURRENT_UNIT
        faults = []
        for drive_id, error in flagged:
            if error & ALERT_BIT:
                faults.append(f"drive {drive_id}: hardware error "
                              f"{self._hardware_error(drive_id)}")
            if error & ~ALERT_BIT & 0xFF:
                faults.append(f"drive {drive_id}: {self._ph.getRxPacketError(error & 0x7F)}")
        return ServoReading(angles=raw[:, 2] * POSITION_UNIT, velocities=raw[:, 1] * VELOCITY_UNIT,
                            torques=currents * self._kt, currents=currents, stamp_ns=stamp_ns,
                            sample_ns=sample_ns, faults=tuple(faults))

    def hold(self) -> None:
        """Current-based position control at the present positions (torque off for the switch)."""
        self._check_open()
        positions = self._sync_read_item(ADDR_PRESENT_POSITION, 4, "read present position")
        goals = [signed(p, 32) for p in positions]
        for drive_id, goal in zip(self.ids, goals, strict=True):
            if abs(goal) > GOAL_POSITION_LIMIT:
                raise ServoBusError(f"drive {drive_id}: present position {goal} is beyond the "
                                    f"hold's +-{GOAL_POSITION_LIMIT} counts", Fault.CONFIGURATION,
                                    drive_id)
        self._set_torque(False)
        self.enabled = False
        self._set_mode(MODE_CURRENT_BASED_POSITION)
        self.holding = True
        self._sync_write(ADDR_GOAL_CURRENT, 2, [self._hold_counts] * self.n_drives,
                         "set the hold's current limit")
        self._sync_write(ADDR_GOAL_POSITION, 4, goals, "set the hold's goal position")
        self._set_torque(True)
        self.enabled = True

    def release(self, torques: np.ndarray | None = None) -> None:
        counts = self.current_counts(self._check_torques(torques))
        self._check_open()
        self._set_torque(False)
        self.enabled = False
        self._set_mode(MODE_CURRENT)
        self.holding = False
        self._sync_write(ADDR_GOAL_CURRENT, 2, counts, "set Goal Current")
        self._set_torque(True)
        self.enabled = True
