"""`haption_virtuose`; LeRobot finds the device class in `haption_virtuose.py` from the config's name."""

from lerobot_dexskills.teleoperators.haption_virtuose.config_haption_virtuose import HaptionVirtuoseConfig

__all__ = ["HaptionVirtuoseConfig"]
