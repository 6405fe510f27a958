"""Pouring: the bottle, holding the spheres, tilted over the bowl."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.envs.sim_skill import SimSkill, register
from lerobot_dexskills.sim.scene import BOTTLE, BOWL_HEIGHT, BOWL_RADIUS, N_SPHERES, POUR_TARGET

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv


def spheres_in_bowl(env: DexSkillsSimEnv) -> int:
    """How many spheres lie inside the bowl's walls."""
    pos = np.array([env.object_pos(f"sphere_{i}") for i in range(N_SPHERES)])
    inside = np.linalg.norm(pos[:, :2] - np.array(POUR_TARGET), axis=1) < BOWL_RADIUS
    return int(np.sum(inside & (pos[:, 2] < BOWL_HEIGHT)))


@register
class Pour(SimSkill):
    """At least half of the spheres inside the bowl, the container held by 3 fingertips."""

    name, object_name, after, steps = "pour", BOTTLE.name, "lift_with_grasp", 162
    objects = (BOTTLE.name,)  # the spheres fill the bottle only: task P (the package) does not exist yet

    def met(self, env: DexSkillsSimEnv) -> bool:
        return bool(env.fingertips_on(self.obj) >= 3 and spheres_in_bowl(env) >= N_SPHERES / 2)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return scripted.PourController(rng=rng)
