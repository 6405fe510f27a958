"""Handing a chain over between skills that hold the hand differently (`SimSkill.hand`):
the wrist turn and hand reshape a teleoperator makes between, e.g., touching a package with
the fingers pointing down and grasping it palm down (tasks B and K).

The robot state has no flange orientation, so the expert turns from the orientation its
chain has commanded (`sim_skill.ChainExpert`), by rotation-vector steps on the robot's held
target, after rising clear of the object; the fingertips move (palm frame) to the new hand shape's,
computed from the observed hand joints by the robot's kinematics.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.layout import STATE_HAND_JOINTS
from lerobot_dexskills.sim.kinematics import Ur5AllegroKinematics
from lerobot_dexskills.sim.scene import ARM_HOME, BOTTLE

CLEAR_RISE, CLEAR_HEIGHT = 0.05, 0.25  # the flange rises this much, and to this height at least, before turning (m)
TURN_STEP = 0.08  # wrist rotation per step (rad)
TIP_STEP = 0.008  # fingertip travel per step towards the new hand shape (m)
TIP_TOL = 0.004  # the reshape is done when every fingertip is this close (m)
RESHAPE_STEPS = 20  # ... or this many steps after the turn (the IK may settle a few mm off)
STEPS = 45  # rise, turn and reshape: at most 42 steps measured (bench_sim_skills: pre_grasp after a touch), for episode lengths


def hand_pose(hand: str, object_name: str) -> tuple[np.ndarray, np.ndarray]:
    """(flange orientation, hand joints) of a hand pose on `object_name`."""
    if hand == "fingers_down":
        return scripted.FINGERS_DOWN, scripted.WIPE_HAND
    if hand == "top":
        return scripted.PALM_DOWN, scripted.PRESHAPE
    return (scripted.SIDE_GRASP if object_name == BOTTLE.name else scripted.PALM_DOWN), scripted.PRESHAPE


@functools.cache
def _kinematics() -> Ur5AllegroKinematics:
    return Ur5AllegroKinematics()


def tips_in_palm(hand_joints: np.ndarray) -> np.ndarray:
    """Fingertip positions (4, 3) in the palm frame for hand joints (16,)."""
    return _kinematics().state(np.concatenate([ARM_HOME, hand_joints])).tips_in_palm


class ReorientController(scripted.ScriptedController):
    """Rise to `CLEAR_HEIGHT`, turn the wrist from `from_rot` (where the chain has it) to
    `to_rot` while moving the fingertips to `to_hand`'s, then act as `then` (the next
    skill's expert)."""

    first_phase = "rise"

    def __init__(self, from_rot: np.ndarray, to_rot: np.ndarray, to_hand: np.ndarray,
                 then: scripted.ScriptedController, rng: np.random.Generator | None = None):  # fmt: skip
        turn = Rotation.from_matrix(to_rot @ from_rot.T).as_rotvec()
        self.turns = int(np.ceil(np.linalg.norm(turn) / TURN_STEP))
        self.turn_step = turn / max(self.turns, 1)
        self.target_tips, self.then = tips_in_palm(to_hand), then
        super().__init__(rng=rng)

    def reset(self) -> None:
        super().reset()
        self.turned = self.reshaped = 0
        self.top: float | None = None

    def act(self, state: np.ndarray, object_pose: np.ndarray) -> np.ndarray:
        if self.phase == "then":
            self.then.flange_rot = self.flange_rot
            return self.then.act(state, object_pose)
        action = super().act(state, object_pose)
        if self.phase == "turn":
            delta = self.target_tips - tips_in_palm(state[STATE_HAND_JOINTS])
            norms = np.linalg.norm(delta, axis=1, keepdims=True)
            action[6:] = (delta * np.minimum(1.0, TIP_STEP / np.maximum(norms, 1e-9))).ravel()
            if self.turned < self.turns:
                action[3:6] = self.turn_step
                self.turned += 1
            else:
                self.reshaped += 1
                if norms.max() < TIP_TOL or self.reshaped >= RESHAPE_STEPS:
                    self.phase = "then"
        return action

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.phase == "rise":
            if self.top is None:
                self.top = max(ee_pos[2] + CLEAR_RISE, CLEAR_HEIGHT)
            action[2] = min(2 * scripted.LIFT_STEP, max(self.top - ee_pos[2], 0.0))
            if self.top - ee_pos[2] < 0.005:
                self.phase = "turn"
