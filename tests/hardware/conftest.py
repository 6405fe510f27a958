"""Fixtures: the joint limits the drivers check, and a robot on the faked rig."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dexskills.robots.ur5_allegro import UR5Allegro, UR5AllegroConfig
from lerobot_dexskills.robots.ur5_allegro.hardware.config import HardwareConfig
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.rig import FakeRig
from lerobot_dexskills.sim.kinematics import N_ARM, Ur5AllegroKinematics

# Generous staleness limits for a shared 2-core test machine: a tactile frame 428 ms late was seen
# with two training runs beside the suite, hand data 299 and 311 ms old with nothing beside it
# (ur_rtde's calls hold the GIL and stall the fakes' and the drivers' threads); the fault tests stop
# the data outright.
TEST_HARDWARE = HardwareConfig(allegro_stale_s=0.5, tactile_timeout_s=0.6)


@pytest.fixture(scope="session")
def hand_limits() -> tuple[np.ndarray, np.ndarray]:
    k = Ur5AllegroKinematics()
    return k.lower[N_ARM:], k.upper[N_ARM:]


def make_rig_robot(tmp_path, hand_limits, hardware: HardwareConfig = TEST_HARDWARE, **rig_kwargs
                   ) -> tuple[UR5Allegro, FakeRig]:
    """A `ur5_allegro` robot whose hardware backend drives the fakes (not yet connected)."""
    config = UR5AllegroConfig(id="rig", calibration_dir=tmp_path, ur5_host="127.0.0.1", allegro_can_channel="fake",
                              hardware=hardware)  # fmt: skip
    robot = UR5Allegro(config)
    rig = FakeRig(*hand_limits, hardware, **rig_kwargs)
    robot.backend = rig.backend()
    return robot, rig


@pytest.fixture
def rig_robot(tmp_path, hand_limits):
    robot, rig = make_rig_robot(tmp_path, hand_limits)
    yield robot, rig
    if robot.is_connected:
        robot.disconnect()
    rig.close()
