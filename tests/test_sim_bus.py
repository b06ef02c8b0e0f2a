"""The simulated servo bus (cdpr_ros.hardware.sim_bus) and the drum conversions and cable
calibration it shares with the real bus (cdpr_ros.hardware.drum)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from cdpr_ros.hardware.drum import CableCalibration, Drum
from cdpr_ros.hardware.servo import Fault, ServoBusError
from cdpr_ros.hardware.sim_bus import SimulatedServoBus
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.kinematics import cable_lengths, sample_feasible, static_tensions
from cdpr_ros.model.robot import load_robot

ROBOT = load_robot("cdpr4")
START = np.array([0.0, 0.0, 1.0])
MS = 1_000_000  # ns


def manual_bus(**kwargs) -> SimulatedServoBus:
    bus = SimulatedServoBus(ROBOT, clock=None, **kwargs)
    bus.open()
    return bus


def hover_torques(bus: SimulatedServoBus, position: np.ndarray = START) -> np.ndarray:
    return bus.calibration.torques(static_tensions(ROBOT, position[None])[0])


# -- drum and calibration ------------------------------------------------------------------

def test_drum_tension_torque_round_trip_and_sign():
    drum = Drum(0.05, -1)
    assert drum.torque(10.0) == pytest.approx(-0.5)  # tau = direction * r * t
    assert drum.tension(drum.torque(7.25)) == pytest.approx(7.25)
    with pytest.raises(ValueError, match="direction"):
        Drum(0.05, 0)
    with pytest.raises(ValueError, match="radius"):
        Drum(-0.05)


def test_calibration_lengths_angles_rates_round_trip():
    cal = CableCalibration(theta0=[0.3, -2.0, 10.0, 0.0], l0=[2.0, 2.5, 3.0, 1.5],
                           drums=(Drum(0.05, 1), Drum(0.05, -1), Drum(0.04, 1), Drum(0.06, -1)))
    angles = np.array([1.3, -2.0, 9.0, 2.0])
    lengths = cal.lengths(angles)
    # Winding (positive turn with direction +1) shortens; direction -1 lengthens.
    assert lengths == pytest.approx([2.0 - 0.05, 2.5, 3.0 + 0.04, 1.5 + 0.12])
    assert cal.angles(lengths) == pytest.approx(angles, abs=1e-12)
    rates = cal.length_rates(np.array([1.0, 1.0, 1.0, 1.0]))
    assert rates == pytest.approx([-0.05, 0.05, -0.04, 0.06])
    assert cal.velocities(rates) == pytest.approx(np.ones(4))
    assert cal.tensions(cal.torques(np.array([1.0, 2.0, 3.0, 4.0]))) == pytest.approx([1, 2, 3, 4])


def test_calibration_from_known_position_gives_the_lengths_elsewhere():
    rng = np.random.default_rng(1)
    theta0 = rng.uniform(-50, 50, 4)
    truth = CableCalibration(theta0, cable_lengths(ROBOT.anchors, START), Drum(0.05))
    positions = sample_feasible(ROBOT, rng, 20, margin=0.2)
    cal = CableCalibration.from_known_position(ROBOT.anchors, START, theta0, Drum(0.05))
    for p in positions:
        angles = truth.angles(cable_lengths(ROBOT.anchors, p))
        assert cal.lengths(angles) == pytest.approx(cable_lengths(ROBOT.anchors, p), abs=1e-12)
        fitted, residual = cal.fit(ROBOT.anchors, angles, guess=START)
        assert fitted == pytest.approx(p, abs=1e-9) and residual < 1e-9


def test_a_wrong_calibration_leaves_a_residual():
    angles = np.zeros(4)
    cal = CableCalibration.from_known_position(ROBOT.anchors, START, angles)
    _, residual = cal.fit(ROBOT.anchors, angles + np.array([0.0, 0.0, 0.0, 1.0]))  # 5 cm off
    assert residual > 5e-3


def test_calibration_save_load_round_trip(tmp_path):
    cal = CableCalibration([0.1, 0.2, 0.3, 0.4], [2.0, 2.1, 2.2, 2.3],
                           (Drum(0.05, 1), Drum(0.05, -1), Drum(0.05, 1), Drum(0.05, 1)),
                           position=START)
    path = cal.save(tmp_path / "sub" / "calibration.yaml")
    back = CableCalibration.load(path, n_cables=4)
    assert back.theta0 == pytest.approx(cal.theta0) and back.l0 == pytest.approx(cal.l0)
    assert back.drums == cal.drums and back.position == pytest.approx(START)
    assert list(tmp_path.glob("sub/.*tmp")) == []  # nothing left of the atomic write


@pytest.mark.parametrize(("text", "match"), [
    (None, "not found"),
    ("cables: [", "not valid YAML"),
    ("- 1\n", "mapping"),
    ("cables: []\n", "'cables' must be a non-empty list"),
    ("cables:\n  - {theta0: 0.0}\n", r"cables\[0\]: missing \['l0'\]"),
    ("cables:\n  - {theta0: 0.0, l0: -1.0}\n", r"cables\[0\]\.l0 must be a positive"),
    ("cables:\n  - {theta0: x, l0: 1.0}\n", r"cables\[0\]\.theta0 must be a number"),
    ("cables:\n  - {theta0: 0, l0: 1, direction: 2}\n", r"cables\[0\]: drum direction"),
    ("cables:\n  - {theta0: 0, l0: 1, speed: 2}\n", r"cables\[0\]: unknown keys \['speed'\]"),
    ("cables:\n  - {theta0: 0, l0: 1}\n", "has 1 cables, the robot 4"),
])
def test_calibration_file_errors_name_the_file_and_field(tmp_path, text, match):
    path = tmp_path / "cal.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises((ValueError, FileNotFoundError), match=match) as info:
        CableCalibration.load(path, n_cables=4)
    assert str(path) in str(info.value)


# -- the bus -------------------------------------------------------------------------------

def test_torque_becomes_cable_force_on_the_plant():
    """Torque / drum radius (with direction) is the tension the plant integrates: the bus and
    a Plant stepped with those tensions agree to rounding."""
    drums = (Drum(0.05, 1), Drum(0.05, -1), Drum(0.05, 1), Drum(0.05, -1))
    cal = CableCalibration.from_known_position(ROBOT.anchors, START, np.zeros(4), drums)
    bus = manual_bus(calibration=cal)
    bus.enable(True)
    plant = Plant(ROBOT, 1)
    plant.reset(START[None])
    tensions = np.array([[6.0, 2.0, 5.0, 1.5], [1.0, 4.0, 2.5, 6.0], [-3.0, 20.0, 4.0, 4.0]])
    t = 0
    for tension in tensions:
        bus.write_torques(np.array([d.torque(x) for d, x in zip(drums, tension, strict=True)]))
        for _ in range(5):
            t += 20 * MS
            bus.advance_to(t)
            plant.step(tension[None], 0.02)  # the plant clips -3 -> 0 and 20 -> 15 N itself
    assert bus.true_position == pytest.approx(plant.position[0], abs=1e-12)
    assert bus.true_velocity == pytest.approx(plant.velocity[0], abs=1e-12)
    reading = bus.read()
    assert cal.tensions(reading.torques) == pytest.approx([0.0, 15.0, 4.0, 4.0])


def test_hover_torques_keep_the_end_effector_still():
    bus = manual_bus()
    bus.enable(True)
    bus.write_torques(hover_torques(bus))
    bus.advance_to(2000 * MS)
    assert bus.true_position == pytest.approx(START, abs=1e-9)


def test_angles_give_the_true_lengths_within_the_encoder_resolution():
    """angle -> length: the reading's angles through the calibration give the true lengths,
    within r * pi / counts (half a count of arc); exact without quantisation."""
    rng = np.random.default_rng(2)
    positions = sample_feasible(ROBOT, rng, 200, margin=0.1)
    theta0 = rng.uniform(-20, 20, 4)
    cal = CableCalibration(theta0, cable_lengths(ROBOT.anchors, START), Drum(0.05))
    for counts, bound in ((4096, 0.05 * math.pi / 4096), (0, 1e-12)):
        bus = manual_bus(calibration=cal, counts_per_rev=counts)
        errors = []
        for p in positions:
            bus.reset(p)
            errors.append(cal.lengths(bus.read().angles) - cable_lengths(ROBOT.anchors, p))
        worst = np.max(np.abs(errors))
        assert worst <= bound + 1e-12, (counts, worst)
    # Quantisation is really there: the errors spread over most of the +-half count.
    bus = manual_bus(calibration=cal, counts_per_rev=4096)
    spread = []
    for p in positions:
        bus.reset(p)
        spread.append(cal.lengths(bus.read().angles) - cable_lengths(ROBOT.anchors, p))
    assert np.max(np.abs(spread)) > 0.8 * 0.05 * math.pi / 4096


def test_read_angles_are_whole_encoder_counts_and_velocities_whole_units():
    bus = manual_bus(counts_per_rev=4096)
    bus.enable(True)
    bus.write_torques(hover_torques(bus) * 0.8)  # falls: velocities not zero
    bus.advance_to(300 * MS)
    reading = bus.read()
    counts = reading.angles * 4096 / (2 * math.pi)
    assert counts == pytest.approx(np.rint(counts), abs=1e-9)
    units = reading.velocities / bus.velocity_resolution
    assert units == pytest.approx(np.rint(units), abs=1e-9) and np.all(units != 0)
    # The velocities are the length rates through the drums: falling lengthens every cable.
    rates = bus.calibration.length_rates(reading.velocities)
    assert np.all(rates > 0)


def test_command_latency_delays_the_effect_of_a_write():
    """A torque written at t acts from t + command_latency: the bus matches a plant that
    changes tension then, not before."""
    latency = 0.03
    bus = manual_bus(command_latency=latency)
    bus.enable(True)
    bus.advance_to(40 * MS)  # the enable took effect at 30 ms
    hover = hover_torques(bus)
    bus.write_torques(hover)
    bus.advance_to(60 * MS)  # written at 40 ms, acts at 70 ms: still falling (zero torque)
    plant = Plant(ROBOT, 1)
    plant.reset(START[None])
    plant.step(np.zeros((1, 4)), 0.03)  # 30..60 ms at zero tension
    assert bus.true_position == pytest.approx(plant.position[0], abs=1e-12)
    bus.advance_to(100 * MS)
    plant.step(np.zeros((1, 4)), 0.01)  # 60..70 ms still zero
    plant.step(bus.calibration.tensions(hover)[None], 0.03)  # 70..100 ms the new command
    assert bus.true_position == pytest.approx(plant.position[0], abs=1e-12)


def test_read_latency_returns_the_state_sampled_that_long_before():
    late = manual_bus(read_latency=0.02)
    now = manual_bus()
    for bus in (late, now):
        bus.enable(True)
        bus.write_torques(hover_torques(bus) * 0.5)
    late.advance_to(120 * MS)
    now.advance_to(100 * MS)
    a, b = late.read(), now.read()
    assert a.stamp_ns == 120 * MS and a.sample_ns == 100 * MS
    assert b.stamp_ns == b.sample_ns == 100 * MS
    assert a.angles == pytest.approx(b.angles) and a.velocities == pytest.approx(b.velocities)


def test_hold_keeps_the_end_effector_still_and_release_resumes():
    bus = manual_bus()
    bus.enable(True)  # zero torque: the end effector falls
    bus.advance_to(200 * MS)
    assert np.linalg.norm(bus.true_velocity) > 1.0
    bus.hold()
    bus.enable(True)  # nothing changes while holding
    assert bus.holding and bus.enabled
    held = bus.true_position
    first = bus.read()
    for k in range(1, 11):
        bus.advance_to((200 + 100 * k) * MS)
        reading = bus.read()
        assert np.all(reading.velocities == 0) and np.all(reading.angles == first.angles)
    assert bus.true_position == pytest.approx(held, abs=0) and np.all(bus.true_velocity == 0)
    # The brake carries the load: the reading shows the tensions that hold the mass there.
    assert bus.calibration.tensions(reading.torques) == pytest.approx(
        static_tensions(ROBOT, held[None])[0])
    with pytest.raises(ServoBusError) as info:
        bus.write_torques(hover_torques(bus, held))
    assert info.value.fault is Fault.HOLDING
    bus.release(hover_torques(bus, held))
    bus.advance_to(2000 * MS)
    assert not bus.holding and bus.true_position == pytest.approx(held, abs=1e-9)


def test_torque_off_locks_the_drums_unless_told_free():
    locked, free = manual_bus(), manual_bus(free_when_disabled=True)
    for bus in (locked, free):
        bus.advance_to(500 * MS)
    assert locked.true_position == pytest.approx(START, abs=0)
    assert free.true_position[2] < START[2] - 1.0  # free fall for 0.5 s: 1.2 m


def test_states_and_bad_torques_are_refused():
    bus = SimulatedServoBus(ROBOT, clock=None)
    with pytest.raises(ServoBusError) as info:
        bus.read()
    assert info.value.fault is Fault.NOT_OPEN
    bus.open()
    with pytest.raises(ServoBusError) as info:
        bus.write_torques(np.zeros(4))
    assert info.value.fault is Fault.NOT_ENABLED
    bus.enable(True)
    with pytest.raises(ValueError, match="expected 4 torques"):
        bus.write_torques(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        bus.write_torques(np.array([0.1, np.nan, 0.1, 0.1]))
    bus.close()
    assert not bus.is_open and bus.holding  # closing a torque-controlled bus holds first


def test_injected_faults():
    bus = manual_bus()
    bus.enable(True)
    bus.fail_next_read("no reply from drive 2")
    with pytest.raises(ServoBusError, match="no reply from drive 2") as info:
        bus.read()
    assert info.value.fault is Fault.COMMUNICATION
    assert bus.read().healthy  # only the next one failed
    bus.fail_next_write()
    with pytest.raises(ServoBusError) as info:
        bus.write_torques(hover_torques(bus))
    assert info.value.fault is Fault.COMMUNICATION
    bus.advance_to(100 * MS)
    assert bus.true_position[2] < START[2]  # the failed write never reached the drives
    bus.set_hardware_error(2, "overload")
    assert bus.read().faults == ("drive 3: overload",)
    bus.write_torques(hover_torques(bus))
    assert bus.read().torques[2] == 0  # the drive cut its torque
    bus.set_hardware_error(2, None)
    assert bus.read().healthy


def test_real_time_clock_integrates_to_now():
    bus = SimulatedServoBus(ROBOT)  # time.monotonic_ns
    bus.open()
    bus.enable(True)  # zero torque: falls
    first = bus.read()
    time.sleep(0.05)
    second = bus.read()
    elapsed = (second.stamp_ns - first.stamp_ns) * 1e-9
    assert 0.05 <= elapsed < 1.0
    # Free fall since enable(), a little before the first read.
    drop = START[2] - bus.true_position[2]
    assert 0.5 * 9.81 * elapsed**2 * 0.99 < drop < 0.5 * 9.81 * (elapsed + 0.5) ** 2
