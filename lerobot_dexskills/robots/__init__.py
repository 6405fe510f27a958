"""LeRobot robots of the plugin; importing registers them (`--robot.type=ur5_allegro`)."""

from lerobot_dexskills.robots.ur5_allegro import UR5Allegro, UR5AllegroConfig

__all__ = ["UR5Allegro", "UR5AllegroConfig"]
