"""Dynamixel X-series drives (XM430 / XM540) in current control, through ``dynamixel-sdk``.

Protocol 2.0 on one RS-485 (or TTL) bus. Each control-cycle direction is one bus transaction:
a GroupSyncWrite of Goal Current (102, 2 bytes) to every drive, and a sync read of the
contiguous block Present Current (126, 2) + Present Velocity (128, 4) + Present Position
(132, 4), 10 bytes per drive. Control table (ROBOTIS e-manual, X-series):

==========================  =======  ====  =================================================
item                        address  size  unit
==========================  =======  ====  =================================================
Return Delay Time           9        1     2 us (EEPROM)
Operating Mode              11       1     0 current, 5 current-based position (EEPROM)
Current Limit               38       2     2.69 mA
Torque Enable               64       1     0 / 1
Hardware Error Status       70       1     bits: 0 voltage, 2 overheating, 3 encoder,
                                           4 electrical shock, 5 overload
Goal Current                102      2     2.69 mA, signed
Goal Position               116      4     1 pulse = 2 pi / 4096 rad, signed (+-256 rev)
Present Current             126      2     2.69 mA, signed
Present Velocity            128      4     0.229 rev/min, signed
Present Position            132      4     2 pi / 4096 rad, signed, multi-turn
==========================  =======  ====  =================================================

Torque -> current by the configured torque constant (N m/A at the output shaft, i.e. at the
drum), clipped to ``current_limit``. The hold (brake) is current-based position control
(mode 5) with Goal Position = the present position and Goal Current = ``hold_current`` as the
limit: the drums stay where they are against the load. Operating Mode is an EEPROM item, so
switching needs torque off for the few ms between the two modes and writes the drive's
EEPROM: holds are events (faults, deactivate), not a per-cycle action.

Present Position is multi-turn in these modes but starts within one turn at power-up, so a
cable calibration holds across restarts of the software, not of the drives' power.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import dynamixel_sdk as sdk
import numpy as np
import serial
import yaml

from cdpr_ros.hardware.drum import DEFAULT_DRUM_RADIUS, Drum, drums_for
from cdpr_ros.hardware.servo import Fault, ServoBus, ServoBusError, ServoReading
from cdpr_ros.paths import config_dir

PROTOCOL_VERSION = 2.0

ADDR_RETURN_DELAY_TIME = 9
ADDR_OPERATING_MODE = 11
ADDR_CURRENT_LIMIT = 38
ADDR_TORQUE_ENABLE = 64
ADDR_HARDWARE_ERROR_STATUS = 70
ADDR_GOAL_CURRENT = 102
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_CURRENT = 126
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
PRESENT_BLOCK = (ADDR_PRESENT_CURRENT, 10)  # 126..135: current, velocity, position

MODE_CURRENT = 0
MODE_CURRENT_BASED_POSITION = 5

CURRENT_UNIT = 2.69e-3  # A per Goal / Present Current count
VELOCITY_UNIT = 0.229 * 2.0 * math.pi / 60.0  # rad/s per Present Velocity count
POSITION_UNIT = 2.0 * math.pi / 4096  # rad per Present / Goal Position count
GOAL_POSITION_LIMIT = 1_048_575  # counts, +-256 rev in current-based position mode
RETURN_DELAY_UNIT_US = 2

HARDWARE_ERROR_BITS: dict[int, str] = {
    0: "input voltage error",
    2: "overheating",
    3: "motor encoder error",
    4: "electrical shock or insufficient power",
    5: "overload",
}
ALERT_BIT = 0x80  # in a status packet's error byte: the drive has a hardware error

# Baud rates both the X-series (Baud Rate(8)) and the SDK's PortHandler accept (the SDK has no
# 4.5 Mbps entry).
BAUDRATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)


@dataclass(frozen=True)
class DynamixelModel:
    """A supported drive: model number (ping), torque constant (N m/A at the output shaft:
    stall torque / stall current at 12 V, e-manual; a bench calibration is better) and the
    factory Current Limit(38) in counts."""

    name: str
    model_number: int
    torque_constant: float
    current_limit_counts: int


MODELS: dict[str, DynamixelModel] = {m.name: m for m in (
    DynamixelModel("XM430-W350", 1020, 4.1 / 2.3, 1193),
    DynamixelModel("XM430-W210", 1030, 3.0 / 2.3, 1193),
    DynamixelModel("XM540-W270", 1120, 2.409, 2047),
)}


def describe_hardware_error(flags: int) -> str:
    """Hardware Error Status bits as words, e.g. ``0x20 (overload)``."""
    names = [name for bit, name in HARDWARE_ERROR_BITS.items() if flags & (1 << bit)]
    return f"0x{flags:02x} ({', '.join(names) or 'unknown bits'})"


def _signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def _le_bytes(value: int, size: int) -> list[int]:
    value &= (1 << (8 * size)) - 1
    return [(value >> (8 * i)) & 0xFF for i in range(size)]


def _from_le(data: Sequence[int]) -> int:
    return sum(int(b) << (8 * i) for i, b in enumerate(data))


@dataclass(frozen=True)
class DynamixelConfig:
    """The bus: ``port`` (serial device), ``baudrate`` (bit/s, the drives' Baud Rate(8)),
    ``ids`` (cable order), ``model`` (a key of :data:`MODELS`), ``torque_constant`` (N m/A;
    None: the model's), ``current_limit`` (A, the largest |Goal Current| sent),
    ``hold_current`` (A, the current limit of the hold; None: ``current_limit``), ``drums``
    (radius and direction per cable), ``return_delay_us`` (Return Delay Time set at open,
    None: left as it is) and ``latency_timer_ms`` (the USB adapter's latency timer, ms: a
    reply is waited for 2 x this + 2 ms + its wire time, the SDK's rule; 16 is the SDK's
    and FTDI's default)."""

    port: str
    ids: tuple[int, ...]
    current_limit: float
    model: str = "XM430-W350"
    baudrate: int = 1_000_000
    torque_constant: float | None = None
    hold_current: float | None = None
    drums: tuple[Drum, ...] | None = None
    return_delay_us: int | None = 0
    latency_timer_ms: float = 16.0

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"'port' must be a serial device path, got {self.port!r}")
        ids = tuple(self.ids)
        if not ids or any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i <= 252
                          for i in ids):
            raise ValueError(f"'ids' must be drive ids in 0..252, got {list(ids)}")
        if len(set(ids)) != len(ids):
            raise ValueError(f"'ids' must be distinct, got {list(ids)}")
        object.__setattr__(self, "ids", ids)
        if self.model not in MODELS:
            raise ValueError(f"'model' must be one of {sorted(MODELS)}, got {self.model!r}")
        if self.baudrate not in BAUDRATES:
            raise ValueError(f"'baudrate' must be one of {list(BAUDRATES)}, got "
                             f"{self.baudrate!r}")
        kt = self.torque_constant
        if kt is not None and not (isinstance(kt, (int, float)) and math.isfinite(kt) and kt > 0):
            raise ValueError(f"'torque_constant' must be a positive number (N m/A), got {kt!r}")
        limit = MODELS[self.model].current_limit_counts * CURRENT_UNIT
        for name in ("current_limit", "hold_current"):
            value = getattr(self, name)
            if value is None and name == "hold_current":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0 < value <= limit:
                raise ValueError(f"'{name}' must be a current in (0, {limit:.3f}] A (the "
                                 f"{self.model}'s limit), got {value!r}")
        object.__setattr__(self, "drums", drums_for(len(ids), self.drums))
        delay = self.return_delay_us
        if delay is not None and (isinstance(delay, bool) or not isinstance(delay, int)
                                  or not 0 <= delay <= 508 or delay % RETURN_DELAY_UNIT_US):
            raise ValueError(f"'return_delay_us' must be an even number of us in 0..508 (or "
                             f"null), got {delay!r}")
        latency = self.latency_timer_ms
        if isinstance(latency, bool) or not isinstance(latency, (int, float)) \
                or not 0 < latency <= 1000:
            raise ValueError(f"'latency_timer_ms' must be in (0, 1000] ms, got {latency!r}")

    @property
    def dxl_model(self) -> DynamixelModel:
        return MODELS[self.model]

    @property
    def kt(self) -> float:
        """Torque constant in use (N m/A)."""
        return float(self.torque_constant or self.dxl_model.torque_constant)

    @property
    def hold_limit(self) -> float:
        return float(self.hold_current if self.hold_current is not None else self.current_limit)

    @classmethod
    def from_dict(cls, data: object) -> DynamixelConfig:
        if not isinstance(data, dict):
            raise ValueError("must be a YAML mapping")
        known = {"port", "baudrate", "model", "ids", "torque_constant", "current_limit",
                 "hold_current", "drum_radius", "directions", "return_delay_us",
                 "latency_timer_ms"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)} (known: {', '.join(sorted(known))})")
        missing = [k for k in ("port", "ids", "current_limit") if data.get(k) is None]
        if missing:
            raise ValueError(f"missing required field(s) {missing}")
        ids = data["ids"]
        if not isinstance(ids, list):
            raise ValueError(f"'ids' must be a list of drive ids, got {ids!r}")
        n = len(ids)
        radius = data.get("drum_radius", DEFAULT_DRUM_RADIUS)
        radii = radius if isinstance(radius, list) else [radius] * n
        directions = data.get("directions", [1] * n)
        if not isinstance(directions, list):
            raise ValueError(f"'directions' must be a list of +1/-1 per cable, got {directions!r}")
        if len(radii) != n or len(directions) != n:
            raise ValueError(f"'drum_radius' and 'directions' need one entry per drive ({n} ids),"
                             f" got {len(radii)} and {len(directions)}")
        drums = []
        for i, (r, d) in enumerate(zip(radii, directions, strict=True)):
            try:
                drums.append(Drum(r, d))
            except ValueError as exc:
                raise ValueError(f"cable {i + 1} ('drum_radius' / 'directions'): {exc}") from exc
        kwargs = {k: data[k] for k in ("port", "baudrate", "model", "torque_constant",
                                       "current_limit", "hold_current", "return_delay_us",
                                       "latency_timer_ms")
                  if k in data}
        return cls(ids=tuple(ids), drums=tuple(drums), **kwargs)

    @classmethod
    def load(cls, path: str | Path | None = None) -> DynamixelConfig:
        """Read a bus YAML (None: ``config/servo_bus.yaml``); errors name the file and field."""
        path = Path(path) if path is not None else config_dir() / "servo_bus.yaml"
        if not path.is_file():
            raise FileNotFoundError(f"servo bus config not found: {path}")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise ValueError(f"servo bus config {path} is not valid YAML: {exc}") from exc
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"servo bus config {path}: {exc}") from exc


def load_config(path: str | Path | None = None) -> DynamixelConfig:
    """:meth:`DynamixelConfig.load`."""
    return DynamixelConfig.load(path)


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
                                           _le_bytes(value, size))
        self._checked(result, error, drive_id, what)

    def _read(self, drive_id: int, address: int, size: int, what: str) -> int:
        assert self._port is not None
        data, result, error = self._ph.readTxRx(self._port, drive_id, address, size)
        self._checked(result, error, drive_id, what)
        return _from_le(data)

    def _sync_write(self, address: int, size: int, values: Sequence[int], what: str,
                    group: sdk.GroupSyncWrite | None = None) -> None:
        """One SYNC_WRITE of ``values`` (cable order) to every drive (no reply)."""
        assert self._port is not None
        if group is None:
            group = sdk.GroupSyncWrite(self._port, self._ph, address, size)
            for drive_id, value in zip(self.ids, values, strict=True):
                group.addParam(drive_id, _le_bytes(value, size))
        else:
            for drive_id, value in zip(self.ids, values, strict=True):
                group.changeParam(drive_id, _le_bytes(value, size))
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
        return [_from_le(d) for d in data]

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
            self._goal_current.addParam(drive_id, _le_bytes(0, 2))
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
        raw = np.array([[_signed(_from_le(d[0:2]), 16), _signed(_from_le(d[2:6]), 32),
                         _signed(_from_le(d[6:10]), 32)] for d in data], dtype=np.float64)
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
        goals = [_signed(p, 32) for p in positions]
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
