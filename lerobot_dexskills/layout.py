"""Names of every vector dimension in the release's layout (see the release's LAYOUT.md).

`observation.state` (27), `observation.haptic_features` (83) and `action` (9) are flat
vectors; LeRobot wants one name per dimension in `features[key]["names"]`. Dimensions
whose meaning the release does not document are named as such (`unknown_*`,
`command_*`) rather than guessed.
"""

from __future__ import annotations

FPS = 20  # samples per second of every release recording
FINGERS = ("finger0", "finger1", "finger2", "finger3")  # the release does not name the Allegro fingers
XYZ = ("x", "y", "z")
TRIU3 = ("00", "01", "02", "11", "12", "22")  # upper triangle of a 3x3 matrix, row-major

STATE_NAMES: list[str] = (
    [f"{f}_joint{j}" for f in FINGERS for j in range(4)]  # 0-15 Allegro joint angles (rad)
    + [f"{f}_tactile_norm" for f in FINGERS]  # 16-19 in [0.0293, 1]; 0.0293 = no contact
    + [f"{f}_contact" for f in FINGERS]  # 20-23 contact status 0/1
    + [f"ee_pos_{a}" for a in XYZ]  # 24-26 end-effector position
)

FEATURE_NAMES: list[str] = (
    [f"ee_dir_{a}" for a in XYZ]  # 0-2 sign of ee velocity with a 0.02 dead-band
    + [f"ee_vel_{a}" for a in XYZ]  # 3-5
    + [f"ee_rotvec_{a}" for a in XYZ]  # 6-8 orientation as a rotation vector
    + [f"ee_angvel_{a}" for a in XYZ]  # 9-11
    + [f"unused_{i}" for i in (12, 13, 14)]  # 12-14 always 0 in the release
    + [f"{f}_{c}" for f in FINGERS for c in (*(f"pos_{a}" for a in XYZ), "quat_0", "quat_1", "quat_2", "quat_3")]
    + [f"{f}_vel_{c}" for f in FINGERS for c in (*(f"pos_{a}" for a in XYZ), "quat_0", "quat_1", "quat_2", "quat_3")]
    + [f"fingertip_pos_logcov_{t}" for t in TRIU3]  # 71-76
    + [f"fingertip_vel_logcov_{t}" for t in TRIU3]  # 77-82
)

ACTION_NAMES: list[str] = [f"command_{i}" for i in range(9)]  # teleop command, semantics undocumented

STATE_DIM, FEATURE_DIM, ACTION_DIM = len(STATE_NAMES), len(FEATURE_NAMES), len(ACTION_NAMES)
WINDOW_FRAMES = 3  # a released sample holds 3 frames ...
WINDOW_STRIDE = 2  # ... 2 samples (0.1 s) apart, newest first

# Slices into the state / feature frames, used by the feature extractor and the policy.
STATE_HAND_JOINTS = slice(0, 16)
STATE_TACTILE_NORM = slice(16, 20)
STATE_CONTACT = slice(20, 24)
STATE_EE_POS = slice(24, 27)
FEAT_EE_DIR = slice(0, 3)
FEAT_EE_VEL = slice(3, 6)
FEAT_EE_ROTVEC = slice(6, 9)
FEAT_EE_ANGVEL = slice(9, 12)
FEAT_UNUSED = slice(12, 15)
FEAT_FINGERTIP_POSE = slice(15, 43)
FEAT_FINGERTIP_VEL = slice(43, 71)
FEAT_POS_LOGCOV = slice(71, 77)
FEAT_VEL_LOGCOV = slice(77, 83)

assert STATE_DIM == 27 and FEATURE_DIM == 83 and ACTION_DIM == 9

# Version of how `observation.state` / `observation.haptic_features` are computed
# (`lerobot_dexskills.features`): a model trained on one version reads another wrongly.
#   1  the release as shipped (fingertip quaternions switch sign between frames);
#   2  canonical fingertip quaternions (a fixed base-frame reference per fingertip);
#   3  EE rotation vector on one branch, release angular velocity without the +-pi wrap,
#      fingertip quaternion signs referenced to the hand (released frames equal version 2's,
#      the simulator's and robot's differ).
# Datasets carry it on their `observation.haptic_features` feature in meta/info.json (the
# one place LeRobot keeps extra metadata through every rewrite of info.json); the dexskills
# policy in its config (`feature_layout_version`).
FEATURE_LAYOUT_VERSION = 3
VERSION_KEY = "feature_layout_version"
HAPTIC_KEY = "observation.haptic_features"


def versioned_features(features: dict[str, dict]) -> dict[str, dict]:
    """Dataset `features` with this code's FEATURE_LAYOUT_VERSION on the haptic feature
    (what every writer of release-layout datasets passes to `LeRobotDataset.create`)."""
    return features | {HAPTIC_KEY: features[HAPTIC_KEY] | {VERSION_KEY: FEATURE_LAYOUT_VERSION}}


def check_feature_layout(version: int, features: dict[str, dict], what: str) -> None:
    """Refuse a dataset (its `features`, e.g. `meta.features`) whose layout version is not
    `version` (a policy's): its features were computed differently from the policy's."""
    found = features.get(HAPTIC_KEY, {}).get(VERSION_KEY)
    if found != version:
        recorded = f"feature layout version {found}" if found is not None else "no feature layout version (written before versions were recorded)"
        raise ValueError(f"{what} has {recorded}, the policy expects version {version}: "
                         "re-convert or re-record the dataset with this lerobot-dexskills")
