"""Plugin entry module: LeRobot imports the module named like the distribution
(`lerobot_policy_dexskills`) and this import registers the dexskills policy, the
ur5_allegro robot, the dexskills_sim env and the teleoperators
(dexskills_expert, dexskills_replay, ...)."""

import lerobot_dexskills  # noqa: F401  (import registers everything)
