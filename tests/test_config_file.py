"""A YAML configuration file that is missing or not YAML is an error naming what it is and the
file, for every loader that reads one (robot description, cable calibration, servo bus)."""

from __future__ import annotations

import pytest

from cdpr_ros.hardware.drum import CableCalibration
from cdpr_ros.hardware.dynamixel_config import DynamixelConfig
from cdpr_ros.model.robot import load_robot

LOADERS = {"robot description": load_robot, "cable calibration": CableCalibration.load,
           "servo bus config": DynamixelConfig.load}


@pytest.mark.parametrize("what", LOADERS)
def test_missing_and_invalid_files_are_named(what, tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(FileNotFoundError, match=f"^{what} not found: {missing}$"):
        LOADERS[what](missing)
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ValueError, match=f"^{what} {bad} is not valid YAML: "):
        LOADERS[what](bad)
