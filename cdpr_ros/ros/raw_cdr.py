"""The loop's messages straight between serialized CDR bytes and numpy numbers.

``create_subscription(..., raw=True)`` hands a callback the serialized message (``bytes``) and
``Publisher.publish(bytes)`` sends bytes as they are; the decoders and encoders here turn those
bytes into small frozen values (and back) without rclpy message objects.

The format is plain CDR (XCDR1), as rmw_fastrtps writes it: a 4-byte encapsulation header
(``00 01``: little endian, ``00 00``: big endian, then 2 option bytes), then the fields in
order, each primitive aligned to its size (float64 to 8) counted from the byte after the
header; a string is a uint32 length counting its NUL, the UTF-8 bytes and the NUL; a sequence
is a uint32 count and the elements; bool is one byte, 0 or 1. Encoders write little endian
(``big_endian=True`` for the other) with zero padding and no end padding: the bytes a publisher
of the message object puts on the wire. Decoders read both endiannesses and accept trailing
bytes only up to the larger of the end padded to 4 and the size that
``rclpy.serialization.serialize_message`` returns: its buffer is the rmw's size estimate, which
reserves 8-byte alignment after an empty float64 sequence too (and leaves padding bytes
uninitialised). Decoded arrays are float64, read-only (views into the bytes when little endian).

Malformed bytes raise :class:`RawMessageError`, whose ``reason`` is one of :data:`REASONS`.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, TypeVar

import numpy as np

STATE_TYPE = "cdpr_msgs/msg/EndEffectorState"
CABLE_FORCES_TYPE = "cdpr_msgs/msg/CableForces"
SETPOINT_TYPE = "cdpr_msgs/msg/TrajectorySetpoint"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"

# truncated: the data ends inside a fixed-size field or a length/count prefix;
# encapsulation: not plain CDR (first two bytes not 00 00 / 00 01);
# count: a sequence count or string length runs past the end of the data;
# string: no terminating NUL, an embedded NUL, or not UTF-8; bool: a byte other than 0 or 1;
# trailing: bytes after the last field beyond padding.
REASONS = ("truncated", "encapsulation", "count", "string", "bool", "trailing")

Data = bytes | bytearray | memoryview
FloatsLike = np.ndarray | Sequence[float]


class RawMessageError(ValueError):
    """Serialized bytes that are not a well-formed message of the expected type."""

    def __init__(self, type_name: str, field: str, reason: str, detail: str) -> None:
        super().__init__(f"{type_name} {field}: {reason} ({detail})")
        self.type_name = type_name
        self.field = field
        self.reason = reason


class _ReadError(Exception):
    """(field, reason, detail) of a read that failed; the decoder adds the type name."""


class _Order(NamedTuple):
    encapsulation: bytes
    head: struct.Struct  # header.stamp.sec int32, .nanosec uint32, frame_id length uint32
    u32: struct.Struct
    f8: np.dtype
    little: bool
    pad_empty: bool  # the rmw's size estimate: align to 8 after an empty float64[] as well


_LE = _Order(b"\x00\x01\x00\x00", struct.Struct("<iII"), struct.Struct("<I"), np.dtype("<f8"),
             True, False)
_BE = _Order(b"\x00\x00\x00\x00", struct.Struct(">iII"), struct.Struct(">I"), np.dtype(">f8"),
             False, False)
_ESTIMATE = _LE._replace(pad_empty=True)
_PAD = tuple(bytes(n) for n in range(8))
_EMPTY = np.empty(0, dtype=np.float64)
_EMPTY.flags.writeable = False


# ---- reading: each takes the data and an offset, returns the value and the next offset ----

def _open(data: Data) -> tuple[bytes, _Order]:
    if not isinstance(data, bytes):
        data = bytes(data)  # decoded arrays are read-only views into immutable bytes
    if len(data) < 4:
        raise _ReadError("encapsulation", "truncated", f"{len(data)} bytes")
    if data[0] != 0 or data[1] > 1:
        raise _ReadError("encapsulation", "encapsulation", f"id {data[:2].hex()}")
    return data, _LE if data[1] else _BE


def _truncated(data: bytes, field: str, pos: int, size: int) -> _ReadError:
    return _ReadError(field, "truncated", f"{size} bytes at offset {pos} of {len(data)}")


def _header(data: bytes, o: _Order) -> tuple[int, int, str, int]:
    """std_msgs/Header at the start: sec, nanosec, frame_id and the next offset."""
    if len(data) < 16:
        raise _truncated(data, "header", 4, 12)
    sec, nanosec, size = o.head.unpack_from(data, 4)
    frame_id, pos = _chars(data, 16, size, "header.frame_id")
    return sec, nanosec, frame_id, pos


def _chars(data: bytes, pos: int, size: int, field: str) -> tuple[str, int]:
    """The ``size`` bytes of a string (NUL included) at ``pos``."""
    end = pos + size
    if end > len(data):
        raise _ReadError(field, "count", f"length {size}, {len(data) - pos} bytes left")
    if size == 0:  # no NUL either: Fast CDR reads it as "", so do we
        return "", pos
    raw = data[pos:end - 1]
    if data[end - 1] or 0 in raw:
        raise _ReadError(field, "string", "no terminating NUL, or an embedded NUL")
    try:
        return raw.decode(), end
    except UnicodeDecodeError as e:
        raise _ReadError(field, "string", f"not UTF-8: {e.reason}") from None


def _uint32(data: bytes, o: _Order, pos: int, field: str) -> tuple[int, int]:
    pos += -pos % 4
    if pos + 4 > len(data):
        raise _truncated(data, field, pos, 4)
    value: int = o.u32.unpack_from(data, pos)[0]
    return value, pos + 4


def _string(data: bytes, o: _Order, pos: int, field: str) -> tuple[str, int]:
    size, pos = _uint32(data, o, pos, field)
    return _chars(data, pos, size, field)


def _strings(data: bytes, o: _Order, pos: int, field: str) -> tuple[tuple[str, ...], int]:
    count, pos = _uint32(data, o, pos, field)
    if count > (len(data) - pos) // 4:  # each string needs its 4-byte length at least
        raise _ReadError(field, "count", f"count {count}, {len(data) - pos} bytes left")
    values = []
    for i in range(count):
        try:
            value, pos = _string(data, o, pos, field)
        except _ReadError as e:
            raise _ReadError(f"{field}[{i}]", *e.args[1:]) from None
        values.append(value)
    return tuple(values), pos


def _boolean(data: bytes, pos: int, field: str) -> tuple[bool, int]:
    if pos >= len(data):
        raise _truncated(data, field, pos, 1)
    value = data[pos]
    if value > 1:
        raise _ReadError(field, "bool", f"byte {value}")
    return value == 1, pos + 1


def _native(array: np.ndarray) -> np.ndarray:
    """A big-endian array as a read-only native one."""
    array = array.astype(np.float64)
    array.flags.writeable = False
    return array


def _floats(data: bytes, o: _Order, pos: int, count: int, field: str) -> tuple[np.ndarray, int]:
    """``count`` float64 in a row (Point/Vector3 fields back to back)."""
    pos += (4 - pos) % 8
    end = pos + 8 * count
    if end > len(data):
        raise _truncated(data, field, pos, 8 * count)
    array = np.frombuffer(data, o.f8, count, pos)
    return (array if o.little else _native(array)), end


def _float_seq(data: bytes, o: _Order, pos: int, field: str) -> tuple[np.ndarray, int]:
    """A float64[]."""
    pos += -pos % 4
    if pos + 4 > len(data):
        raise _truncated(data, field, pos, 4)
    (count,) = o.u32.unpack_from(data, pos)
    if count == 0:
        return _EMPTY, pos + 4
    pos += 4 + (-pos) % 8  # pos + 4 aligned to 8 counted from the header's end
    if count > (len(data) - pos) // 8:
        raise _ReadError(field, "count", f"count {count}, {len(data) - pos} bytes left")
    array = np.frombuffer(data, o.f8, count, pos)
    return (array if o.little else _native(array)), pos + 8 * count


V = TypeVar("V")


def _check_end(data: bytes, pos: int, write: Callable[[V, _Order], bytearray], value: V) -> None:
    """Nothing but padding after the last field (``pos``): the end padded to 4, or the rmw's
    size estimate (``write`` in estimate mode) when that is longer."""
    end = len(data)
    if end > pos + -pos % 4 and end > len(write(value, _ESTIMATE)):
        raise _ReadError("<end>", "trailing", f"{end - pos} bytes after the last field")


# ---- writing: each appends one field to a bytearray that starts with the encapsulation ----

def _put_header(buf: bytearray, o: _Order, sec: int, nanosec: int, frame_id: str) -> None:
    if not (-2**31 <= sec < 2**31 and 0 <= nanosec < 2**32):
        raise ValueError(f"header.stamp: sec {sec} is not int32 or nanosec {nanosec} not uint32")
    raw = _utf8(frame_id, "header.frame_id")
    buf += o.head.pack(sec, nanosec, len(raw) + 1)
    buf += raw
    buf.append(0)


def _utf8(value: str, field: str) -> bytes:
    raw = value.encode()
    if 0 in raw:
        raise ValueError(f"{field}: a NUL character in the string")
    return raw


def _put_uint32(buf: bytearray, o: _Order, value: int, field: str) -> None:
    if not 0 <= value < 2**32:
        raise ValueError(f"{field}: {value} is not a uint32")
    buf += _PAD[-len(buf) % 4]
    buf += o.u32.pack(value)


def _put_string(buf: bytearray, o: _Order, value: str, field: str) -> None:
    raw = _utf8(value, field)
    _put_uint32(buf, o, len(raw) + 1, field)
    buf += raw
    buf.append(0)


def _put_strings(buf: bytearray, o: _Order, values: Sequence[str], field: str) -> None:
    _put_uint32(buf, o, len(values), field)
    for i, value in enumerate(values):
        _put_string(buf, o, value, f"{field}[{i}]")


def _put_floats(buf: bytearray, o: _Order, values: FloatsLike, count: int, field: str) -> None:
    array = np.asarray(values, dtype=o.f8)
    if array.shape != (count,):
        raise ValueError(f"{field}: shape {array.shape}, expected ({count},)")
    buf += _PAD[(4 - len(buf)) % 8]
    buf += array.tobytes()


def _put_float_seq(buf: bytearray, o: _Order, values: FloatsLike, field: str) -> None:
    array = np.asarray(values, dtype=o.f8)
    if array.ndim != 1:
        raise ValueError(f"{field}: shape {array.shape}, expected one dimension")
    _put_uint32(buf, o, len(array), field)
    if len(array) or o.pad_empty:
        buf += _PAD[(4 - len(buf)) % 8]
        buf += array.tobytes()


def _encode(type_name: str, write: Callable[[V, _Order], bytearray], value: V,
            big_endian: bool) -> bytes:
    try:
        return bytes(write(value, _BE if big_endian else _LE))
    except ValueError as e:
        raise ValueError(f"{type_name} {e}") from None


# ---- the four messages ----

def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a ROS time in ns, as ``builtin_interfaces/Time`` holds it."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nanosec


@dataclass(frozen=True, slots=True, eq=False)
class _Stamped:
    """The header each loop message starts with: the stamp (sec, nanosec) and ``frame_id``."""

    sec: int
    nanosec: int
    frame_id: str

    @property
    def stamp_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec


@dataclass(frozen=True, slots=True, eq=False)
class RawState(_Stamped):
    """``cdpr_msgs/msg/EndEffectorState``."""

    TYPE: ClassVar[str] = STATE_TYPE
    position: np.ndarray  # (3,)
    velocity: np.ndarray  # (3,)
    cable_lengths: np.ndarray
    tensions: np.ndarray


@dataclass(frozen=True, slots=True, eq=False)
class RawCableForces(_Stamped):
    """``cdpr_msgs/msg/CableForces``."""

    TYPE: ClassVar[str] = CABLE_FORCES_TYPE
    tensions: np.ndarray
    controller: str


@dataclass(frozen=True, slots=True, eq=False)
class RawSetpoint(_Stamped):
    """``cdpr_msgs/msg/TrajectorySetpoint``."""

    TYPE: ClassVar[str] = SETPOINT_TYPE
    position: np.ndarray  # (3,)
    velocity: np.ndarray  # (3,)
    acceleration: np.ndarray  # (3,)
    trajectory: str
    index: int
    segment: int
    final: bool


@dataclass(frozen=True, slots=True, eq=False)
class RawJointState(_Stamped):
    """``sensor_msgs/msg/JointState``."""

    TYPE: ClassVar[str] = JOINT_STATE_TYPE
    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def decode_state(data: Data) -> RawState:
    try:
        data, o = _open(data)
        sec, nanosec, frame_id, pos = _header(data, o)
        pv, pos = _floats(data, o, pos, 6, "position, velocity")
        cable_lengths, pos = _float_seq(data, o, pos, "cable_lengths")
        tensions, pos = _float_seq(data, o, pos, "tensions")
        value = RawState(sec, nanosec, frame_id, pv[:3], pv[3:], cable_lengths, tensions)
        _check_end(data, pos, _write_state, value)
        return value
    except _ReadError as e:
        raise RawMessageError(STATE_TYPE, *e.args) from None


def _write_state(value: RawState, o: _Order) -> bytearray:
    buf = bytearray(o.encapsulation)
    _put_header(buf, o, value.sec, value.nanosec, value.frame_id)
    _put_floats(buf, o, value.position, 3, "position")
    _put_floats(buf, o, value.velocity, 3, "velocity")
    _put_float_seq(buf, o, value.cable_lengths, "cable_lengths")
    _put_float_seq(buf, o, value.tensions, "tensions")
    return buf


def encode_state(value: RawState, *, big_endian: bool = False) -> bytes:
    return _encode(STATE_TYPE, _write_state, value, big_endian)


def decode_cable_forces(data: Data) -> RawCableForces:
    try:
        data, o = _open(data)
        sec, nanosec, frame_id, pos = _header(data, o)
        tensions, pos = _float_seq(data, o, pos, "tensions")
        controller, pos = _string(data, o, pos, "controller")
        value = RawCableForces(sec, nanosec, frame_id, tensions, controller)
        _check_end(data, pos, _write_cable_forces, value)
        return value
    except _ReadError as e:
        raise RawMessageError(CABLE_FORCES_TYPE, *e.args) from None


def _write_cable_forces(value: RawCableForces, o: _Order) -> bytearray:
    buf = bytearray(o.encapsulation)
    _put_header(buf, o, value.sec, value.nanosec, value.frame_id)
    _put_float_seq(buf, o, value.tensions, "tensions")
    _put_string(buf, o, value.controller, "controller")
    return buf


def encode_cable_forces(value: RawCableForces, *, big_endian: bool = False) -> bytes:
    return _encode(CABLE_FORCES_TYPE, _write_cable_forces, value, big_endian)


def decode_setpoint(data: Data) -> RawSetpoint:
    try:
        data, o = _open(data)
        sec, nanosec, frame_id, pos = _header(data, o)
        pva, pos = _floats(data, o, pos, 9, "position, velocity, acceleration")
        trajectory, pos = _string(data, o, pos, "trajectory")
        index, pos = _uint32(data, o, pos, "index")
        segment, pos = _uint32(data, o, pos, "segment")
        final, pos = _boolean(data, pos, "final")
        value = RawSetpoint(sec, nanosec, frame_id, pva[:3], pva[3:6], pva[6:], trajectory,
                            index, segment, final)
        _check_end(data, pos, _write_setpoint, value)
        return value
    except _ReadError as e:
        raise RawMessageError(SETPOINT_TYPE, *e.args) from None


def _write_setpoint(value: RawSetpoint, o: _Order) -> bytearray:
    buf = bytearray(o.encapsulation)
    _put_header(buf, o, value.sec, value.nanosec, value.frame_id)
    _put_floats(buf, o, value.position, 3, "position")
    _put_floats(buf, o, value.velocity, 3, "velocity")
    _put_floats(buf, o, value.acceleration, 3, "acceleration")
    _put_string(buf, o, value.trajectory, "trajectory")
    _put_uint32(buf, o, value.index, "index")
    _put_uint32(buf, o, value.segment, "segment")
    buf.append(1 if value.final else 0)
    return buf


def encode_setpoint(value: RawSetpoint, *, big_endian: bool = False) -> bytes:
    return _encode(SETPOINT_TYPE, _write_setpoint, value, big_endian)


def decode_joint_state(data: Data) -> RawJointState:
    try:
        data, o = _open(data)
        sec, nanosec, frame_id, pos = _header(data, o)
        name, pos = _strings(data, o, pos, "name")
        position, pos = _float_seq(data, o, pos, "position")
        velocity, pos = _float_seq(data, o, pos, "velocity")
        effort, pos = _float_seq(data, o, pos, "effort")
        value = RawJointState(sec, nanosec, frame_id, name, position, velocity, effort)
        _check_end(data, pos, _write_joint_state, value)
        return value
    except _ReadError as e:
        raise RawMessageError(JOINT_STATE_TYPE, *e.args) from None


def _write_joint_state(value: RawJointState, o: _Order) -> bytearray:
    buf = bytearray(o.encapsulation)
    _put_header(buf, o, value.sec, value.nanosec, value.frame_id)
    _put_strings(buf, o, value.name, "name")
    _put_float_seq(buf, o, value.position, "position")
    _put_float_seq(buf, o, value.velocity, "velocity")
    _put_float_seq(buf, o, value.effort, "effort")
    return buf


def encode_joint_state(value: RawJointState, *, big_endian: bool = False) -> bytes:
    return _encode(JOINT_STATE_TYPE, _write_joint_state, value, big_endian)


class RejectCounter(Counter[str]):
    """Rejected messages by reason (``RawMessageError.reason``), for a node's diagnostics."""

    last: RawMessageError | None = None

    def decode(self, decoder: Callable[[bytes], V], data: bytes) -> V | None:
        """``decoder(data)``, or None (counted, the error kept as ``last``) if malformed."""
        try:
            return decoder(data)
        except RawMessageError as e:
            self[e.reason] += 1
            self.last = e
            return None
