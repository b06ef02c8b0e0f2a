"""The Dynamixel X-series (XM430 / XM540) control table, units, models and byte order: what the
drives' registers mean, without the SDK (Protocol 2.0, ROBOTIS e-manual, X-series).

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

Present Position is multi-turn in these modes but starts within one turn at power-up, so a
cable calibration holds across restarts of the software, not of the drives' power.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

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


def signed(value: int, bits: int) -> int:
    """``value``, an unsigned ``bits``-bit register, as two's complement."""
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def le_bytes(value: int, size: int) -> list[int]:
    """``value`` as the ``size`` little-endian bytes of a register (negative: two's
    complement)."""
    value &= (1 << (8 * size)) - 1
    return [(value >> (8 * i)) & 0xFF for i in range(size)]


def from_le(data: Sequence[int]) -> int:
    """Little-endian register bytes as an unsigned integer."""
    return sum(int(b) << (8 * i) for i, b in enumerate(data))
