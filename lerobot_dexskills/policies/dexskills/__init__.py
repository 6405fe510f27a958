"""The DexSkills segmentation policy: the haptic segmenter network and its LeRobot wrapper."""
