"""The touching skills, fingers pointing down onto the object: pre_touch, touch, wipe_forth,
wipe_back (the sponge wiping the table under the hand, as in the paper's tasks A and D).

Each `SimSkill` binds its goal to its expert; each starts from `pre_touch` (Table I's "Pre").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.envs.sim_skill import POSE_TOL, SimSkill, register
from lerobot_dexskills.sim.robot_description import PALM_OFFSET
from lerobot_dexskills.sim.scene import SPONGE

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

HOVER = 0.01  # pre_touch: the straight fingertips this far above the object's top (m)
TOUCH_CONTACTS = 2  # fingertips a touch needs
TOUCH_DISPLACEMENT = 0.005  # a touch moves the object less than this (m)
MAX_TILT = np.deg2rad(15.0)  # the sponge must stay flatter than this while wiping
WIPE_DISTANCE = 0.08  # sponge travel along the wipe a wipe needs (m)
WIPE_CONTACTS = 2  # fingertips that must press on the sponge while it travels


def pretouch_flange_pos(object_pos: np.ndarray, half_height: float) -> np.ndarray:
    """Fingers down, the straight fingertips `HOVER` above the top of the object."""
    return object_pos + np.array([0.0, 0.0, half_height + PALM_OFFSET + scripted.WIPE_REACH + HOVER])


class PreTouchController(scripted.ScriptedController):
    """`pre_touch`: rise to the height of the pose above the object (`pretouch_flange_pos`),
    move over to it, then hold."""

    first_phase = "rise"

    def __init__(self, rng: np.random.Generator | None = None, half_height: float = 0.0):
        self.half_height = half_height
        super().__init__(rng=rng)

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        goal = pretouch_flange_pos(pose[:3], self.half_height)
        if self.phase == "rise":  # the straight fingers reach far down: up to the goal's height first, then across
            self._move(action, ee_pos, np.array([ee_pos[0], ee_pos[1], max(goal[2], ee_pos[2])]), 0.01, then="move")
        elif self.phase == "move":
            self._move(action, ee_pos, goal, 0.005, then="hold")


class TouchController(scripted.ScriptedController):
    """`touch`: lower the fingertips until `TOUCH_CONTACTS` touch, then hold still."""

    first_phase = "lower"

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if contact.sum() >= TOUCH_CONTACTS:
            self.phase = "hold"
        if self.phase == "lower":
            action[2] = -scripted.WIPE_PRESS


@register
class PreTouch(SimSkill):
    """Flange within 2 cm of the pose with the fingertips just above the object, no contact."""

    name, object_name, hand, steps = "pre_touch", SPONGE.name, "fingers_down", 17

    def met(self, env: DexSkillsSimEnv) -> bool:
        goal = pretouch_flange_pos(env.object_pos(self.obj), self.half_height)
        return bool(np.linalg.norm(env.flange_pos() - goal) < POSE_TOL and self.free(env))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return PreTouchController(rng=rng, half_height=self.half_height)


@register
class Touch(SimSkill):
    """At least 2 fingertips on the object, displaced less than 5 mm from where it was."""

    name, object_name, after, hand, steps = "touch", SPONGE.name, "pre_touch", "fingers_down", 4

    def met(self, env: DexSkillsSimEnv) -> bool:
        moved = np.linalg.norm(env.object_pos(self.obj) - self.ref_pos)
        return bool(env.fingertips_on(self.obj) >= TOUCH_CONTACTS and moved < TOUCH_DISPLACEMENT)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return TouchController(rng=rng)


class Wipe(SimSkill):
    """The object pushed at least 8 cm along `direction` x while at least 2 fingertips press
    on it, resting on the table and tilted less than 15 deg throughout (the count restarts
    when it tips or loses the fingers)."""

    direction: float
    object_name, after, hand, steps = SPONGE.name, "pre_touch", "fingers_down", 43

    def begin(self, env: DexSkillsSimEnv) -> None:
        super().begin(env)
        self.travel, self._last_x = 0.0, None

    def met(self, env: DexSkillsSimEnv) -> bool:
        x = float(env.object_pos(self.obj)[0])
        on = env.fingertips_on(self.obj) >= WIPE_CONTACTS
        if not (on and self.tilt(env) < MAX_TILT and abs(self.raised(env)) < 0.005):
            self.travel, self._last_x = 0.0, None
            return False
        if self._last_x is not None:
            self.travel += max(self.direction * (x - self._last_x), 0.0)
        self._last_x = x
        return self.travel >= WIPE_DISTANCE

    def expert(self, rng=None) -> scripted.ScriptedController:
        return scripted.WipeController(rng=rng, direction=self.direction)


@register
class WipeForth(Wipe):
    name, direction = "wipe_forth", 1.0


@register
class WipeBack(Wipe):
    name, direction = "wipe_back", -1.0
