"""LeRobot policies of the DexSkills plugin."""
