"""The raw CDR codec (cdpr_ros.ros.raw_cdr, #25) against rclpy's own serializer: random
messages covering every field (empty and long arrays, unicode and long strings, extreme stamps,
NaN payloads and infinities compared bitwise, bool both ways) encode to rclpy's bytes and decode
from them to the message's fields; big-endian bytes decode alike; malformed bytes are rejected
with a named reason. No DDS: ``serialize_message`` / ``deserialize_message`` only.

``serialize_message`` leaves padding bytes uninitialised (whatever the buffer held) and returns
the rmw's size estimate, which can run past the message (it reserves 8-byte alignment after an
empty float64[] too); the bytes a publisher puts on the wire are the same with zero padding and
the exact length (the GOLDEN bytes below, captured from a raw subscription on loopback). So an
encoding is checked to equal ``serialize_message`` at every byte it does not pad, to have the
wire's length, and to deserialize in rclpy to the same fields."""

from __future__ import annotations

import struct
from array import array
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from cdpr_ros.ros.raw_cdr import (
    REASONS,
    RawCableForces,
    RawJointState,
    RawMessageError,
    RawSetpoint,
    RawState,
    RejectCounter,
    decode_cable_forces,
    decode_joint_state,
    decode_setpoint,
    decode_state,
    encode_cable_forces,
    encode_joint_state,
    encode_setpoint,
    encode_state,
)

N_RANDOM = 250
INT32 = (-2**31, 2**31 - 1)
ALPHABET = list("az09 _/-.AZ") + list("äöüßéψΩ中文") + ["🤖", "🚀", "\u200b", "\u0301"]
SPECIALS = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, 1.7976931348623157e308])

# Wire bytes of the message objects below as an rclpy publisher sent them (raw subscription,
# rmw_fastrtps_cpp, Jazzy): zero padding, no end padding.
GOLDEN = {
    "state": "0001000000000000000000000300000061620000" + "00" * 48 + "0000000000000000",
    "forces": "000100000000000000000000010000000000000000000000020000006100",
    "setpoint": "0001000000000000000000000100000000000000" + "00" * 72
                + "02000000780000000000000000000000" + "01",
}


def bits(values: Any) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)


def floats(rng: np.random.Generator, n: int) -> np.ndarray:
    """n float64: normal, specials, and raw bit patterns (any NaN payload) mixed."""
    out = rng.normal(0.0, 10.0, n)
    kind = rng.integers(0, 3, n)
    out[kind == 1] = rng.choice(SPECIALS, int((kind == 1).sum()))
    out[kind == 2] = rng.integers(0, 2**64, int((kind == 2).sum()), dtype=np.uint64).view(
        np.float64)
    return out


def length(rng: np.random.Generator) -> int:
    return int(rng.choice([0, 0, 1, 7, 1000, int(rng.integers(2, 30))]))


def text(rng: np.random.Generator) -> str:
    n = int(rng.choice([0, 1, 3, 7, 100, 1000]))
    return "".join(rng.choice(ALPHABET, n)) if n else ""


def stamp(rng: np.random.Generator) -> tuple[int, int]:
    sec = int(rng.choice([INT32[0], INT32[1], -1, 0, 1, int(rng.integers(*INT32))]))
    nanosec = int(rng.choice([0, 999_999_999, int(rng.integers(0, 10**9))]))
    return sec, nanosec


def vec(target: Any, values: np.ndarray) -> None:
    target.x, target.y, target.z = (float(v) for v in values)


def darray(values: np.ndarray) -> array:
    out = array("d")
    out.frombytes(values.tobytes())
    return out


def header(msg: Any, sec: int, nanosec: int, frame_id: str) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame_id


def random_state(rng: np.random.Generator) -> tuple[RawState, Any]:
    raw = RawState(*stamp(rng), text(rng), floats(rng, 3), floats(rng, 3),
                   floats(rng, length(rng)), floats(rng, length(rng)))
    msg = EndEffectorState()
    header(msg, raw.sec, raw.nanosec, raw.frame_id)
    vec(msg.position, raw.position)
    vec(msg.velocity, raw.velocity)
    msg.cable_lengths, msg.tensions = darray(raw.cable_lengths), darray(raw.tensions)
    return raw, msg


def random_forces(rng: np.random.Generator) -> tuple[RawCableForces, Any]:
    raw = RawCableForces(*stamp(rng), text(rng), floats(rng, length(rng)), text(rng))
    msg = CableForces(tensions=darray(raw.tensions), controller=raw.controller)
    header(msg, raw.sec, raw.nanosec, raw.frame_id)
    return raw, msg


def random_setpoint(rng: np.random.Generator) -> tuple[RawSetpoint, Any]:
    raw = RawSetpoint(*stamp(rng), text(rng), floats(rng, 3), floats(rng, 3), floats(rng, 3),
                      text(rng), int(rng.choice([0, 1, 2**32 - 1, int(rng.integers(0, 2**32))])),
                      int(rng.choice([0, 2**32 - 1, int(rng.integers(0, 2**32))])),
                      bool(rng.integers(0, 2)))
    msg = TrajectorySetpoint(trajectory=raw.trajectory, index=raw.index, segment=raw.segment,
                             final=raw.final)
    header(msg, raw.sec, raw.nanosec, raw.frame_id)
    vec(msg.position, raw.position)
    vec(msg.velocity, raw.velocity)
    vec(msg.acceleration, raw.acceleration)
    return raw, msg


def random_joints(rng: np.random.Generator) -> tuple[RawJointState, Any]:
    names = tuple(text(rng) for _ in range(int(rng.choice([0, 1, 4, 7, 50]))))
    raw = RawJointState(*stamp(rng), text(rng), names, floats(rng, length(rng)),
                        floats(rng, length(rng)), floats(rng, length(rng)))
    msg = JointState(name=list(names), position=darray(raw.position),
                     velocity=darray(raw.velocity), effort=darray(raw.effort))
    header(msg, raw.sec, raw.nanosec, raw.frame_id)
    return raw, msg


def xyz(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


# type key -> (random pair, encode, decode, msg class, fields as plain values (key, value) of a
# raw value, and of a message)
TYPES: dict[str, tuple[Callable[..., Any], Callable[..., bytes], Callable[..., Any], type,
                       Callable[[Any], list[tuple[str, Any]]],
                       Callable[[Any], list[tuple[str, Any]]]]] = {
    "state": (random_state, encode_state, decode_state, EndEffectorState,
              lambda r: [("position", bits(r.position)), ("velocity", bits(r.velocity)),
                         ("cable_lengths", bits(r.cable_lengths)),
                         ("tensions", bits(r.tensions))],
              lambda m: [("position", bits(xyz(m.position))), ("velocity", bits(xyz(m.velocity))),
                         ("cable_lengths", bits(m.cable_lengths)),
                         ("tensions", bits(m.tensions))]),
    "forces": (random_forces, encode_cable_forces, decode_cable_forces, CableForces,
               lambda r: [("tensions", bits(r.tensions)), ("controller", r.controller)],
               lambda m: [("tensions", bits(m.tensions)), ("controller", m.controller)]),
    "setpoint": (random_setpoint, encode_setpoint, decode_setpoint, TrajectorySetpoint,
                 lambda r: [("position", bits(r.position)), ("velocity", bits(r.velocity)),
                            ("acceleration", bits(r.acceleration)),
                            ("trajectory", r.trajectory), ("index", r.index),
                            ("segment", r.segment), ("final", r.final)],
                 lambda m: [("position", bits(xyz(m.position))),
                            ("velocity", bits(xyz(m.velocity))),
                            ("acceleration", bits(xyz(m.acceleration))),
                            ("trajectory", m.trajectory), ("index", m.index),
                            ("segment", m.segment), ("final", m.final)]),
    "joints": (random_joints, encode_joint_state, decode_joint_state, JointState,
               lambda r: [("name", list(r.name)), ("position", bits(r.position)),
                          ("velocity", bits(r.velocity)), ("effort", bits(r.effort))],
               lambda m: [("name", list(m.name)), ("position", bits(m.position)),
                          ("velocity", bits(m.velocity)), ("effort", bits(m.effort))]),
}


def raw_fields(key: str, raw: Any) -> list[tuple[str, Any]]:
    return [("stamp", (raw.sec, raw.nanosec)), ("frame_id", raw.frame_id), *TYPES[key][4](raw)]


def msg_fields(key: str, msg: Any) -> list[tuple[str, Any]]:
    return [("stamp", (msg.header.stamp.sec, msg.header.stamp.nanosec)),
            ("frame_id", msg.header.frame_id), *TYPES[key][5](msg)]


def assert_same(got: list[tuple[str, Any]], want: list[tuple[str, Any]]) -> None:
    for (name, a), (_, b) in zip(got, want, strict=True):
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        else:
            assert type(a) is type(b) and a == b, name


def pairs(key: str, seed: int) -> list[tuple[Any, Any]]:
    rng = np.random.default_rng(seed)
    return [TYPES[key][0](rng) for _ in range(N_RANDOM)]


def wire(key: str, raw: Any) -> bytes:
    return TYPES[key][1](raw)


@pytest.mark.parametrize("key", TYPES)
def test_random_messages_encode_to_rclpy_bytes_and_decode_from_them(key):
    _, encode, decode, msg_cls, _, _ = TYPES[key]
    seen_slack = False
    for raw, msg in pairs(key, seed=25 + len(key)):
        want = msg_fields(key, msg)
        assert_same(raw_fields(key, raw), want)  # the message holds what was drawn
        ser = serialize_message(msg)
        assert_same(raw_fields(key, decode(ser)), want)
        enc = encode(raw)
        assert len(enc) <= len(ser)
        seen_slack |= len(enc) < len(ser)
        a, b = np.frombuffer(enc, np.uint8), np.frombuffer(ser[:len(enc)], np.uint8)
        assert not ((a != b) & (a != 0)).any(), "differs from rclpy beyond zero padding"
        assert_same(msg_fields(key, deserialize_message(enc, msg_cls)), want)
        assert_same(raw_fields(key, decode(enc)), want)
        # the decoder allows the estimate's slack (or padding to 4), not one byte more
        allowed = max(len(ser), len(enc) + -len(enc) % 4)
        decode(ser + bytes(allowed - len(ser)))
        with pytest.raises(RawMessageError) as e:
            decode(ser + bytes(allowed - len(ser) + 1))
        assert e.value.reason == "trailing"
    if key != "setpoint":
        assert seen_slack  # the estimate's overshoot was exercised


@pytest.mark.parametrize("key", ["state", "forces", "setpoint"])
def test_encodings_are_the_bytes_a_publisher_sends(key):
    raw = {"state": RawState(0, 0, "ab", np.zeros(3), np.zeros(3), np.zeros(0), np.zeros(0)),
           "forces": RawCableForces(0, 0, "", np.zeros(0), "a"),
           "setpoint": RawSetpoint(0, 0, "", np.zeros(3), np.zeros(3), np.zeros(3), "x", 0, 0,
                                   True)}[key]
    assert wire(key, raw).hex() == GOLDEN[key]


@pytest.mark.parametrize("key", TYPES)
def test_big_endian_decodes_like_little_endian(key):
    _, encode, decode, msg_cls, _, _ = TYPES[key]
    for raw, msg in pairs(key, seed=7)[:60]:
        big = encode(raw, big_endian=True)
        assert big[:2] == b"\x00\x00" and len(big) == len(encode(raw))
        assert_same(raw_fields(key, decode(big)), raw_fields(key, decode(encode(raw))))
        assert_same(msg_fields(key, deserialize_message(big, msg_cls)), msg_fields(key, msg))


def test_hand_built_big_endian_cable_forces():
    body = (struct.pack(">iI", -5, 999_999_999) + struct.pack(">I", 4) + b"map\x00"
            + struct.pack(">I", 2) + bytes(4) + struct.pack(">2d", 1.5, -np.inf)
            + struct.pack(">I", 4) + "pïd".encode()[:3] + b"\x00")
    forces = decode_cable_forces(b"\x00\x00\x00\x00" + body)
    assert (forces.sec, forces.nanosec, forces.frame_id) == (-5, 999_999_999, "map")
    assert forces.tensions.tolist() == [1.5, -np.inf] and forces.controller == "p\u00ef"
    assert forces.stamp_ns == -5 * 10**9 + 999_999_999


def reason(decode: Callable[[bytes], Any], data: bytes | bytearray) -> str:
    with pytest.raises(RawMessageError) as e:
        decode(bytes(data))
    assert e.value.reason in REASONS
    message = str(e.value)
    assert "\n" not in message and e.value.type_name in message and e.value.field in message
    return e.value.reason


@pytest.mark.parametrize("key", TYPES)
def test_every_truncation_is_rejected(key):
    decode = TYPES[key][2]
    rng = np.random.default_rng(3)
    for raw, _ in [TYPES[key][0](rng) for _ in range(3)] + pairs(key, seed=1)[:2]:
        data = wire(key, raw)
        if len(data) > 3000:
            continue
        reasons = {reason(decode, data[:n]) for n in range(len(data))}
        assert reasons <= {"truncated", "count"}
        assert {reason(decode, data[:n]) for n in range(4)} == {"truncated"}
        assert reason(decode, data[:10]) == "truncated"  # inside the stamp


def test_rejections_name_their_reason():
    state = RawState(1, 2, "ab", np.ones(3), np.ones(3), np.ones(2), np.ones(1))
    data = bytearray(encode_state(state))  # frame_id "ab\0" at 16..19, cable count at 68
    assert decode_state(bytes(data)).cable_lengths.tolist() == [1.0, 1.0]
    for header in (b"\x00\x02", b"\x00\x03", b"\x00\x07", b"\x01\x01", b"\x00\x11"):
        assert reason(decode_state, header + data[2:]) == "encapsulation"
    for count in (5, 1000, 2**31, 2**32 - 1):  # 32 bytes follow the count
        assert reason(decode_state, data[:68] + struct.pack("<I", count) + data[72:]) == "count"
    for bad, why in ((b"abc", "string"), (b"a\x00\x00", "string"), (b"\xffb\x00", "string"),
                     (b"\xc3\x28\x00", "string")):
        assert reason(decode_state, data[:16] + bad + data[19:]) == why
    assert reason(decode_state, data[:12] + struct.pack("<I", 2**32 - 1) + data[16:]) == "count"
    assert len(data) == 108  # a multiple of 4, no empty sequence: no trailing byte allowed
    assert reason(decode_state, data + bytes(1)) == "trailing"
    assert reason(decode_state, data + bytes(4)) == "trailing"
    names = bytearray(encode_joint_state(RawJointState(0, 0, "", ("a",), np.ones(1),
                                                       np.zeros(0), np.zeros(0))))
    assert reason(decode_joint_state, names[:20] + struct.pack("<I", 2**30) + names[24:]) \
        == "count"
    setpoint = bytearray(encode_setpoint(RawSetpoint(0, 0, "", np.ones(3), np.ones(3),
                                                     np.ones(3), "", 1, 2, False)))
    assert reason(decode_setpoint, setpoint[:-1] + b"\x02") == "bool"
    assert decode_setpoint(setpoint[:-1] + b"\x01").final is True


def test_inputs_other_than_bytes_and_empty_strings():
    forces = RawCableForces(3, 4, "", np.arange(3.0), "pid")
    data = encode_cable_forces(forces)
    for view in (memoryview(data), bytearray(data)):
        assert decode_cable_forces(view).tensions.tolist() == [0.0, 1.0, 2.0]
    decoded = decode_cable_forces(data)
    assert not decoded.tensions.flags.writeable
    # a string of length 0 (no NUL) reads as "", as Fast CDR reads it
    empty = encode_cable_forces(RawCableForces(0, 0, "", np.zeros(0), ""))
    assert empty[24:] == b"\x01\x00\x00\x00\x00"  # the controller
    assert decode_cable_forces(empty[:24] + bytes(4)).controller == ""


def test_encoder_rejects_values_a_message_cannot_hold():
    ok = RawState(0, 0, "", np.zeros(3), np.zeros(3), np.zeros(1), np.zeros(1))
    bad = [RawState(2**31, 0, "", ok.position, ok.velocity, ok.tensions, ok.tensions),
           RawState(0, -1, "", ok.position, ok.velocity, ok.tensions, ok.tensions),
           RawState(0, 0, "a\x00", ok.position, ok.velocity, ok.tensions, ok.tensions),
           RawState(0, 0, "", np.zeros(2), ok.velocity, ok.tensions, ok.tensions),
           RawState(0, 0, "", ok.position, ok.velocity, np.zeros((2, 2)), ok.tensions)]
    for value in bad:
        with pytest.raises(ValueError, match="EndEffectorState"):
            encode_state(value)
    with pytest.raises(ValueError, match="index"):
        encode_setpoint(RawSetpoint(0, 0, "", np.zeros(3), np.zeros(3), np.zeros(3), "", -1, 0,
                                    False))


def test_reject_counter_counts_by_reason():
    counter = RejectCounter()
    good = encode_cable_forces(RawCableForces(0, 0, "", np.zeros(1), ""))
    assert counter.decode(decode_cable_forces, good) is not None
    assert counter.decode(decode_cable_forces, good[:7]) is None
    assert counter.decode(decode_cable_forces, good[:7]) is None
    assert counter.decode(decode_cable_forces, b"\x01\x00\x00\x00") is None
    assert counter == {"truncated": 2, "encapsulation": 1}
    assert counter.last is not None and counter.last.reason == "encapsulation"
