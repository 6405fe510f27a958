"""Grasp geometry and a scripted reference controller for the `dexskills_sim` tasks.

The hand grasps palm down: flange horizontal, fingers pointing along +x (away from the
robot), palm facing the table. In the palm frame, fingers flex towards +x (down in the
world) and the thumb opposes them along the palm z axis, so an object is grasped with
its centre at `GRASP_POINT` (palm frame). Tasks use this geometry for their starting
conditions and success checks; `ScriptedController` uses it to act. The controller is
the reference the tests hold the env to (it must succeed, doing nothing must fail), and
`lerobot_dexskills.envs.scripted_policy` wraps it as a LeRobot policy for `lerobot-eval`.
"""

from __future__ import annotations

import numpy as np

from lerobot_dexskills.layout import STATE_CONTACT, STATE_EE_POS

# Flange orientation of the palm-down grasp: columns are the palm x, y, z axes in the world.
PALM_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# Fingers pointing down (the UR5 home orientation), for touching and wiping from above.
FINGERS_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
GRASP_POINT = np.array([0.07, 0.0, 0.05])  # object centre in the palm frame at grasp (m)
PREGRASP_LIFT = 0.05  # the pre-grasp flange pose is this far above the grasp pose (m)
# Hand joint preshape (16,), solved by IK: fingertips 7 cm below the palm and 11 cm out
# along it, the thumb rotated under the palm 2.5 cm behind its base: a 13.6 cm wide opening.
PRESHAPE = np.array([-0.057, 0.629, 0.0, 0.0, 0.0, 0.629, 0.0, 0.0, 0.057, 0.629, 0.0, 0.0,
                     1.396, -0.03, 0.157, 1.635])  # fmt: skip
CLOSE_STEP = 0.006  # fingertip travel per step while closing (m)
SQUEEZE_STEPS = 8  # closing steps kept after all four fingertips report contact
LIFT_STEP = 0.01  # flange rise per step while lifting (m)


def grasp_flange_pos(object_pos: np.ndarray) -> np.ndarray:
    """Flange position that puts `object_pos` at `GRASP_POINT` of the palm-down hand."""
    from lerobot_dexskills.sim.robot_description import PALM_OFFSET

    palm = object_pos - PALM_DOWN @ GRASP_POINT
    return palm - PALM_DOWN[:, 2] * PALM_OFFSET


def pregrasp_flange_pos(object_pos: np.ndarray) -> np.ndarray:
    """The pre-grasp pose `reach` ends at: the grasp pose, `PREGRASP_LIFT` higher."""
    return grasp_flange_pos(object_pos) + np.array([0.0, 0.0, PREGRASP_LIFT])


class ScriptedController:
    """Phase machine: reach the pre-grasp pose, descend, close until all four contacts,
    squeeze, lift. Acts on the env's observation (state 27 and the object's pose)."""

    def __init__(self, max_ee_step_m: float = 0.02):
        self.max_step = max_ee_step_m
        self.reset()

    def reset(self) -> None:
        self.phase = "reach"
        self.squeeze = 0

    def _toward(self, ee_pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Half the remaining distance, capped: the arm lags its target by about a step."""
        step = 0.5 * (goal - ee_pos)
        norm = np.linalg.norm(step)
        return step if norm <= self.max_step else step * (self.max_step / norm)

    def act(self, state: np.ndarray, object_pos: np.ndarray) -> np.ndarray:
        """The 18-d action (ΔEE 6, ΔFingertip 4x3 in the palm frame) for one step."""
        action = np.zeros(18)
        ee_pos, contact = state[STATE_EE_POS], state[STATE_CONTACT]
        if self.phase == "reach":
            goal = pregrasp_flange_pos(object_pos)
            action[:3] = self._toward(ee_pos, goal)
            if np.linalg.norm(goal - ee_pos) < 0.01:
                self.phase = "descend"
        elif self.phase == "descend":
            goal = grasp_flange_pos(object_pos)
            action[:3] = self._toward(ee_pos, goal)
            if np.linalg.norm(goal - ee_pos) < 0.006:
                self.phase = "close"
        elif self.phase == "close":
            # Fingers (palm +z side) close towards -z, the thumb towards +z.
            for i in range(4):
                if contact[i] < 0.5 or self.squeeze > 0:
                    action[6 + 3 * i + 2] = CLOSE_STEP if i == 3 else -CLOSE_STEP
            if contact.min() > 0.5:
                self.squeeze += 1
            if self.squeeze >= SQUEEZE_STEPS:
                self.phase = "lift"
        else:  # lift, squeezing lightly to keep the grasp
            action[2] = LIFT_STEP
            for i in range(4):
                action[6 + 3 * i + 2] = 0.003 if i == 3 else -0.003
        return action
