"""Pouring: a container holding the spheres (the bottle, or the package in task P), tipped
over the bowl until they roll out of its opening."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.envs.orient_skills import twist_axis
from lerobot_dexskills.envs.sim_skill import SimSkill, register
from lerobot_dexskills.sim.scene import BOTTLE, BOWL_HEIGHT, BOWL_RADIUS, N_SPHERES, PACKAGE, POUR_TARGET

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

TILT_STEP = 0.08  # container tilt per step while pouring (rad)
POUR_TILT = 2.6  # the opening's final angle from straight up (rad): 150 deg, so the spheres roll out


@dataclasses.dataclass(frozen=True)
class Container:
    """Where a container opens and how it is tipped."""

    mouth: tuple[float, float, float]  # unit vector in the object's frame, from its centre to the opening
    reach: float  # its centre to the opening (m)
    rest_tilt: float  # the opening's angle from straight up as the container is carried (rad)
    carry_height: float  # the opening's height over the bowl as the tilt begins (m)
    pour_height: float  # ... at full tilt, lowered in proportion to the tilt (m)
    roll_axis: tuple[float, float, float] | None  # the world axis it tips about; None: the flange's own


CONTAINERS = {
    # Held upright in the side grasp, tipped about +y (mouth towards +x); its bottom clears the bowl.
    BOTTLE.name: Container((0.0, 0.0, 1.0), BOTTLE.size[2] / 2, 0.0, 0.30, 0.12, (0.0, 1.0, 0.0)),
    # Held level palm down, its open -x end towards the bowl, rolled end down about the grip axis.
    PACKAGE.name: Container((-1.0, 0.0, 0.0), PACKAGE.size[0] / 2, np.pi / 2, 0.16, 0.10, None),
}


def spheres_in_bowl(env: DexSkillsSimEnv) -> int:
    """How many spheres lie inside the bowl's walls."""
    pos = np.array([env.object_pos(f"sphere_{i}") for i in range(N_SPHERES)])
    inside = np.linalg.norm(pos[:, :2] - np.array(POUR_TARGET), axis=1) < BOWL_RADIUS
    return int(np.sum(inside & (pos[:, 2] < BOWL_HEIGHT)))


class PourController(scripted.ScriptedController):
    """`pour`: from the container held as lifted, carry its opening over the bowl, then tip
    it (the opening down) until the opening points `POUR_TILT` from straight up, as measured
    on the container, keeping the opening over the bowl; then hold it there."""

    first_phase = "carry"

    def __init__(self, rng: np.random.Generator | None = None, obj: str = BOTTLE.name):
        self.obj, self.container = obj, CONTAINERS[obj]
        super().__init__(rng=rng)

    def reset(self) -> None:
        super().reset()
        self.axis: np.ndarray | None = None  # the roll axis, fixed as the pour begins

    def _roll_axis(self, mouth: np.ndarray) -> np.ndarray:
        if self.container.roll_axis is not None:
            return np.array(self.container.roll_axis)
        axis = twist_axis(self.obj, self.flange_rot)
        return axis if np.cross(axis, mouth)[2] < 0 else -axis  # the sign that lowers the opening

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        c = self.container
        mouth_dir = Rotation.from_quat(pose[3:7]).as_matrix() @ np.array(c.mouth)
        if self.axis is None:
            self.axis = self._roll_axis(mouth_dir)
        # The opening's angle from straight up, signed about the roll axis.
        tilt = float(np.clip(np.arctan2(np.cross([0.0, 0.0, 1.0], mouth_dir) @ self.axis, mouth_dir[2]), 0.0, POUR_TILT))
        progress = max(tilt - c.rest_tilt, 0.0) / (POUR_TILT - c.rest_tilt)
        goal = np.array([*POUR_TARGET, c.carry_height + (c.pour_height - c.carry_height) * progress])
        mouth = pose[:3] + mouth_dir * c.reach
        # The container is held firmly: a flange step moves the opening by about the same step.
        action[:3] = self._toward(mouth, goal)
        if self.phase == "carry" and np.linalg.norm(goal - mouth) < 0.02:
            self.phase = "tilt"
        if self.phase == "tilt":
            action[3:6] = self.axis * min(TILT_STEP, POUR_TILT - tilt)
            if tilt >= POUR_TILT - 0.01:
                self.phase = "hold"


@register
class Pour(SimSkill):
    """At least half of the spheres inside the bowl, the container held by 3 fingertips."""

    name, object_name, after, steps = "pour", BOTTLE.name, "lift_with_grasp", 162
    objects = tuple(CONTAINERS)  # the spheres fill the task's container (`envs.tasks`)

    def met(self, env: DexSkillsSimEnv) -> bool:
        return bool(env.fingertips_on(self.obj) >= 3 and spheres_in_bowl(env) >= N_SPHERES / 2)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return PourController(rng=rng, obj=self.obj)
