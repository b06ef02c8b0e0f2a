"""The tuned PID gains file: written by save_gains, read by load_gains (nearest dt)."""

from __future__ import annotations

import pytest
import yaml

from cdpr_ros.control.gains import default_gains_file, load_gains, save_gains
from cdpr_ros.control.pid import PIDGains


def test_round_trip_merges_and_rounds(tmp_path):
    path = tmp_path / "gains.yaml"
    first = PIDGains(kp=63.151234, ki=5.21429, kd=11.73081, gravity_ff=False,
                     mapping="transpose", accel_ff=False, i_limit=7.5)
    save_gains(path, {0.1: (first, 0.0123456789)}, "fine")
    save_gains(path, {0.02: (PIDGains(kp=1.0, ki=2.0, kd=3.0), 0.5)}, "paper")  # merged in
    data = yaml.safe_load(path.read_text())
    assert list(data["gains"]) == [0.02, 0.1]  # sorted by dt
    assert data["gains"][0.1]["tuning_cost_m"] == 0.012346
    assert data["mode"] == "paper" and "cdpr-eval tune" in data["note"]
    assert load_gains(path, 0.1) == PIDGains(kp=63.1512, ki=5.2143, kd=11.7308,
                                              gravity_ff=False, mapping="transpose",
                                              accel_ff=False, i_limit=7.5)
    assert load_gains(path, 0.02) == PIDGains(kp=1.0, ki=2.0, kd=3.0)


def test_nearest_tuned_period(tmp_path):
    path = tmp_path / "gains.yaml"
    save_gains(path, {dt: (PIDGains(kp=dt * 100), 0.0) for dt in (0.02, 0.1, 0.5)}, "fine")
    assert load_gains(path, 0.001).kp == pytest.approx(2.0)
    assert load_gains(path, 0.07).kp == pytest.approx(10.0)
    assert load_gains(path, 0.29).kp == pytest.approx(10.0)
    assert load_gains(path, 0.31).kp == pytest.approx(50.0)
    assert load_gains(path, 5.0).kp == pytest.approx(50.0)


def test_the_shipped_table():
    shipped = yaml.safe_load(default_gains_file().read_text())["gains"]
    for dt, entry in shipped.items():
        gains = load_gains(None, dt)
        assert (gains.kp, gains.ki, gains.kd) == (entry["kp"], entry["ki"], entry["kd"])


@pytest.mark.parametrize("text, match", [
    ("gains: [unclosed", "not valid YAML"),
    ("- just\n- a list\n", "expected a mapping"),
    ("mode: fine\n", "no 'gains' table"),
    ("gains: {}\n", "no 'gains' table"),
    ("gains: {fast: {kp: 1.0}}\n", "control periods"),
    ("gains: {0.1: 12.0}\n", "must be a mapping"),
    ("gains: {0.1: {kp: 1.0, colour: red}}\n", "colour"),
    ("gains: {0.1: {kp: -1.0}}\n", "kp must be finite"),
    ("gains: {0.1: {mapping: sideways}}\n", "mapping"),
])
def test_bad_files_are_refused_naming_the_file(tmp_path, text, match):
    path = tmp_path / "bad_gains.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_gains(path, 0.1)
    assert str(path) in str(info.value)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_gains(tmp_path / "nope.yaml", 0.1)


def test_save_refuses_to_merge_into_a_bad_file(tmp_path):
    path = tmp_path / "bad_gains.yaml"
    for text in ("gains: [unclosed", "- a list\n", "gains: [1, 2]\n"):
        path.write_text(text)
        with pytest.raises(ValueError) as info:
            save_gains(path, {0.1: (PIDGains(), 0.0)}, "fine")
        assert str(path) in str(info.value)
        assert path.read_text() == text  # left as it was
