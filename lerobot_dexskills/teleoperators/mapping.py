"""Pure mappings from operator commands to the `ur5_allegro` action `[ΔEE (6), ΔFingertip (4x3)]`.

A 6-DoF command is a twist in [-1, 1]^6 (flange x, y, z translation and rotation about the
base axes), a grip in [-1, 1] (+1 closes, -1 opens) and the fingers it moves; each is scaled
by a step size per control step, below the robot's caps (the robot enforces them anyway).
Closing moves the fingertips in the palm frame the way the scripted grasp does: the three
fingers towards -z, the thumb (finger 3) towards +z.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS

CLOSING = np.array([[0.0, 0.0, -1.0]] * 3 + [[0.0, 0.0, 1.0]])  # palm frame, per fingertip
# Keyboard: key -> (twist axis, sign). Translation w/s x, a/d y, r/f z; rotation i/k, j/l, u/o.
KEY_TWIST = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "r": (2, 1), "f": (2, -1),
             "i": (3, 1), "k": (3, -1), "j": (4, 1), "l": (4, -1), "u": (5, 1), "o": (5, -1)}  # fmt: skip
CLOSE_KEY, OPEN_KEY = "c", "v"
FINGER_KEYS = ("1", "2", "3", "4")  # held with c/v: only those fingers move (none held: all)


@dataclass(frozen=True)
class StepSizes:
    ee_m: float = 0.005  # flange translation per step at full command (m)
    ee_rad: float = 0.05  # flange rotation per step at full command (rad)
    fingertip_m: float = 0.003  # fingertip travel per step at full grip (m)


def delta_action(twist: np.ndarray, grip: float, fingers: np.ndarray, steps: StepSizes) -> dict[str, float]:
    """The action of a 6-DoF command: `twist` (6,) and `grip` clipped to [-1, 1], `fingers`
    (4,) booleans selecting the fingertips the grip moves."""
    twist = np.clip(np.asarray(twist, dtype=float), -1.0, 1.0)
    tips = np.clip(grip, -1.0, 1.0) * steps.fingertip_m * CLOSING * np.asarray(fingers, dtype=float)[:, None]
    values = np.concatenate([twist[:3] * steps.ee_m, twist[3:] * steps.ee_rad, tips.ravel()])
    return dict(zip(ACTION_KEYS, values.tolist(), strict=True))


def keys_to_command(pressed: Iterable[str]) -> tuple[np.ndarray, float, np.ndarray]:
    """(twist, grip, fingers) of the keys held down (single characters, any case)."""
    keys = {k.lower() for k in pressed}
    twist = np.zeros(6)
    for key, (axis, sign) in KEY_TWIST.items():
        twist[axis] += sign * (key in keys)
    grip = float((CLOSE_KEY in keys) - (OPEN_KEY in keys))
    fingers = np.array([k in keys for k in FINGER_KEYS])
    return twist, grip, fingers if fingers.any() else np.ones(4, dtype=bool)


def pose_delta(previous: np.ndarray, current: np.ndarray) -> np.ndarray:
    """The flange increment (6,: m, rotation vector in rad, base frame, applied on the left)
    that moves a leader pose `previous` to `current`, each (7,): position and (x, y, z, w)
    quaternion."""
    rot = Rotation.from_quat(current[3:7]) * Rotation.from_quat(previous[3:7]).inv()
    return np.concatenate([current[:3] - previous[:3], rot.as_rotvec()])
