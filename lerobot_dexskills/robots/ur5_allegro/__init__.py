"""The `ur5_allegro` robot (UR5 + Allegro + tactile fingertips) with its backends."""

from lerobot_dexskills.robots.ur5_allegro.config_ur5_allegro import UR5AllegroConfig
from lerobot_dexskills.robots.ur5_allegro.processor import (
    ReleaseObservationProcessorStep,
    make_release_observation_processor,
    raw_frame,
    release_dataset_features,
)
from lerobot_dexskills.robots.ur5_allegro.ur5_allegro import ACTION_KEYS, OBSERVATION_KEYS, UR5Allegro

__all__ = ["ACTION_KEYS", "OBSERVATION_KEYS", "ReleaseObservationProcessorStep", "UR5Allegro", "UR5AllegroConfig",
           "make_release_observation_processor", "raw_frame", "release_dataset_features"]
