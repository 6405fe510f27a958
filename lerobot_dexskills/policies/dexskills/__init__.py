"""The DexSkills segmentation policy: the haptic segmenter network and its LeRobot wrapper."""

from lerobot_dexskills.policies.dexskills import processor_dexskills  # noqa: F401  registers its processor steps
