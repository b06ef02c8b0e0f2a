"""A small Dynamixel Protocol 2.0 servo emulator on a pseudo-terminal (test code).

The emulated drives sit behind the pty's master side; a program opens the slave path as a
serial port (``dynamixel_sdk.PortHandler`` does, through pyserial) and talks to them with the
real packet code. Handled: PING, READ, WRITE, SYNC_READ, SYNC_WRITE, with CRC-16 (IBM, poly
0x8005, computed here bit by bit, not with the SDK's table) and byte stuffing both ways. Each
drive has its own control table (X-series addresses, see
``cdpr_ros.hardware.dynamixel_table``): EEPROM items are refused while torque is on, Goal
Current is limited by Current Limit(38), a hardware error sets the status packets' alert bit
and, for the bits in Shutdown(63), turns torque off. Physics is minimal: with torque on,
Present Current follows Goal Current in current mode; in current-based position mode Present
Position goes to Goal Position; positions and velocities are otherwise set by the test.

Faults: :meth:`DynamixelEmulator.corrupt_next_reply` (bad CRC), :meth:`drop_next_reply`
(no reply: the host times out), :meth:`set_hardware_error`.
"""

from __future__ import annotations

import os
import select
import threading
import tty
from collections import Counter

HEADER = bytes([0xFF, 0xFF, 0xFD, 0x00])
BROADCAST = 0xFE
PING, READ, WRITE, SYNC_READ, SYNC_WRITE, STATUS = 0x01, 0x02, 0x03, 0x82, 0x83, 0x55
ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE, ERR_DATA_LENGTH, ERR_DATA_LIMIT, ERR_ACCESS = (
    2, 3, 4, 5, 6, 7)
ALERT = 0x80
EEPROM_END = 64  # addresses below are EEPROM: writable with torque off only
TABLE_SIZE = 700


def crc16(data: bytes) -> int:
    """CRC-16/IBM as Protocol 2.0 uses it: poly 0x8005, init 0, MSB first, no final xor."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def stuff(prefix: bytes, body: bytes) -> bytes:
    """``body`` (instruction and parameters) with an extra 0xFD after each FF FF FD, counting
    the bytes of ``prefix`` (header, id, length) before it."""
    out = bytearray(prefix)
    for byte in body:
        out.append(byte)
        if out[-3:] == b"\xff\xff\xfd" and len(out) > len(prefix):
            out.append(0xFD)
    return bytes(out[len(prefix):])


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(body) \
                and body[i + 1] == 0xFD:
            i += 1  # drop the stuffed FD
        i += 1
    return bytes(out)


def packet(dxl_id: int, body: bytes) -> bytes:
    """A whole packet: header, id, length, stuffed ``body`` (instruction onwards), CRC."""
    # The length field counts the stuffed body and the CRC; stuff with a provisional length.
    stuffed = stuff(HEADER + bytes([dxl_id, 0, 0]), body)
    length = len(stuffed) + 2
    head = HEADER + bytes([dxl_id, length & 0xFF, length >> 8])
    stuffed = stuff(head, body)
    frame = head + stuffed
    crc = crc16(frame)
    return frame + bytes([crc & 0xFF, crc >> 8])


class Drive:
    """One emulated X-series drive: a control table and the rules of its items."""

    def __init__(self, dxl_id: int, model_number: int = 1020, current_limit: int = 1193) -> None:
        self.id = dxl_id
        self.table = bytearray(TABLE_SIZE)
        for address, size, value in (
            (0, 2, model_number), (6, 1, 48), (7, 1, dxl_id), (8, 1, 3), (9, 1, 250),
            (11, 1, 3), (13, 1, 2), (38, 2, current_limit), (44, 4, 350), (63, 1, 0x34),
            (68, 1, 2),
        ):
            self.set(address, size, value)

    def get(self, address: int, size: int, signed: bool = False) -> int:
        value = int.from_bytes(self.table[address:address + size], "little")
        if signed and value & (1 << (8 * size - 1)):
            value -= 1 << (8 * size)
        return value

    def set(self, address: int, size: int, value: int) -> None:
        self.table[address:address + size] = (value & ((1 << (8 * size)) - 1)).to_bytes(
            size, "little")

    @property
    def torque_on(self) -> bool:
        return bool(self.table[64])

    @property
    def error_byte(self) -> int:
        return ALERT if self.table[70] else 0

    def write(self, address: int, data: bytes) -> int:
        """Apply a WRITE; the status error number (0 = done)."""
        if address + len(data) > TABLE_SIZE:
            return ERR_ACCESS
        if address < EEPROM_END and self.torque_on:
            return ERR_ACCESS
        if address <= 102 < address + len(data) and address + len(data) >= 104:
            goal = int.from_bytes(data[102 - address:104 - address], "little", signed=True)
            if abs(goal) > self.get(38, 2):
                return ERR_DATA_LIMIT
        if address == 64 and data[0] == 1 and self.table[70] & self.table[63]:
            return ERR_ACCESS  # shut down: only a reboot turns torque on again
        self.table[address:address + len(data)] = data
        self.update()
        return 0

    def update(self) -> None:
        """The minimal physics (see the module docstring)."""
        mode = self.table[11]
        if not self.torque_on:
            self.set(126, 2, 0)
        elif mode == 0:
            self.set(126, 2, self.get(102, 2, signed=True))
        elif mode == 5:
            self.set(132, 4, self.get(116, 4, signed=True))
            self.set(128, 4, 0)


class DynamixelEmulator:
    """Drives with ``ids`` behind a pty; :attr:`port` is the device path to open.

    :attr:`instructions` counts the instruction packets received by (instruction, id).
    """

    def __init__(self, ids: tuple[int, ...] = (1, 2, 3, 4), model_number: int = 1020,
                 current_limit: int = 1193) -> None:
        self.drives = {i: Drive(i, model_number, current_limit) for i in ids}
        self.instructions: Counter[tuple[int, int]] = Counter()
        self.lock = threading.Lock()
        self._corrupt: list[int | None] = []
        self._drop: list[int | None] = []
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline before pyserial opens it
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._buffer = bytearray()
        self._thread = threading.Thread(target=self._serve, name="dxl-emulator", daemon=True)
        self._thread.start()

    # -- test controls ---------------------------------------------------------------------

    def corrupt_next_reply(self, drive_id: int | None = None) -> None:
        """Send the next status packet (of ``drive_id``, or any) with a wrong CRC."""
        with self.lock:
            self._corrupt.append(drive_id)

    def drop_next_reply(self, drive_id: int | None = None) -> None:
        """Do not send the next status packet (of ``drive_id``, or any)."""
        with self.lock:
            self._drop.append(drive_id)

    def set_hardware_error(self, drive_id: int, bits: int) -> None:
        """Set Hardware Error Status(70); bits in Shutdown(63) turn torque off."""
        with self.lock:
            drive = self.drives[drive_id]
            drive.table[70] = bits
            if bits & drive.table[63]:
                drive.table[64] = 0
                drive.update()

    def set_present(self, drive_id: int, position: int | None = None,
                    velocity: int | None = None, current: int | None = None) -> None:
        """Present Position / Velocity / Current in counts."""
        with self.lock:
            drive = self.drives[drive_id]
            for address, size, value in ((132, 4, position), (128, 4, velocity),
                                         (126, 2, current)):
                if value is not None:
                    drive.set(address, size, value)

    def get(self, drive_id: int, address: int, size: int, signed: bool = False) -> int:
        with self.lock:
            return self.drives[drive_id].get(address, size, signed)

    def count(self, instruction: int) -> int:
        """Instruction packets received of that kind (any id)."""
        return sum(n for (inst, _), n in self.instructions.items() if inst == instruction)

    def close(self) -> None:
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            os.close(fd)

    def __enter__(self) -> DynamixelEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the serial line -------------------------------------------------------------------

    def _serve(self) -> None:
        while True:
            ready, _, _ = select.select([self._master, self._wake_r], [], [])
            if self._wake_r in ready:
                return
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            self._buffer += data
            out = bytearray()
            with self.lock:
                while (pkt := self._next_packet()) is not None:
                    out += self._handle(*pkt)
            if out:
                os.write(self._master, bytes(out))

    def _next_packet(self) -> tuple[int, bytes, bool] | None:
        """(id, unstuffed instruction + parameters, CRC ok) of the next whole packet."""
        start = self._buffer.find(HEADER)
        if start < 0:
            del self._buffer[:-3]
            return None
        del self._buffer[:start]
        if len(self._buffer) < 7:
            return None
        length = self._buffer[5] | self._buffer[6] << 8
        total = 7 + length
        if len(self._buffer) < total:
            return None
        frame = bytes(self._buffer[:total])
        del self._buffer[:total]
        crc_ok = crc16(frame[:-2]) == (frame[-2] | frame[-1] << 8)
        return frame[4], unstuff(frame[7:-2]), crc_ok

    def _status(self, drive: Drive, error: int, params: bytes = b"") -> bytes:
        for faults in (self._drop, self._corrupt):
            if drive.id in faults or None in faults:
                faults.remove(drive.id if drive.id in faults else None)
                if faults is self._drop:
                    return b""
                frame = packet(drive.id, bytes([STATUS, error | drive.error_byte]) + params)
                return frame[:-1] + bytes([frame[-1] ^ 0x5A])
        return packet(drive.id, bytes([STATUS, error | drive.error_byte]) + params)

    def _handle(self, dxl_id: int, body: bytes, crc_ok: bool) -> bytes:
        if not body:
            return b""
        inst, params = body[0], body[1:]
        self.instructions[(inst, dxl_id)] += 1
        drive = self.drives.get(dxl_id)
        if not crc_ok:
            return self._status(drive, ERR_CRC) if drive is not None else b""
        if inst == SYNC_WRITE and dxl_id == BROADCAST:
            address = params[0] | params[1] << 8
            size = params[2] | params[3] << 8
            for k in range(4, len(params), size + 1):
                target = self.drives.get(params[k])
                if target is not None:
                    target.write(address, params[k + 1:k + 1 + size])
            return b""
        if inst == SYNC_READ and dxl_id == BROADCAST:
            address = params[0] | params[1] << 8
            size = params[2] | params[3] << 8
            out = b""
            for target_id in params[4:]:
                target = self.drives.get(target_id)
                if target is not None:
                    out += self._status(target, 0, bytes(target.table[address:address + size]))
            return out
        if drive is None:
            return b""
        if inst == PING:
            return self._status(drive, 0, bytes(drive.table[0:2]) + bytes([drive.table[6]]))
        if inst == READ:
            address = params[0] | params[1] << 8
            size = params[2] | params[3] << 8
            if address + size > TABLE_SIZE:
                return self._status(drive, ERR_ACCESS)
            return self._status(drive, 0, bytes(drive.table[address:address + size]))
        if inst == WRITE:
            address = params[0] | params[1] << 8
            return self._status(drive, drive.write(address, params[2:]))
        return self._status(drive, ERR_INSTRUCTION)
