"""The first `dexskills_sim` tasks, named after the paper's skills (`lerobot_dexskills.skills`).

Each task sets a starting condition (the paper starts some skills from "pre-established
verified conditions"), randomises the object pose from the episode seed, and judges
success on the object or the hand only, never on time or on the expert's progress:

- Reach: the flange within 3 cm of the pre-grasp pose above the sponge, no fingertip contact.
- Grasp: at least 3 fingertips on the package and the package raised 1 cm (it follows the hand).
- Lift with Grasp: the package raised at least 5 cm with at least 3 fingertips on it, held
  so for 1 s (20 consecutive steps).
- Wipe Forth: the sponge wipes the table under the hand (as in the paper's Task A, where
  the sponge on the table is touched, wiped back and forth, then grasped): pushed at
  least 8 cm along +x while at least 2 fingertips press on it, resting on the table and
  tilted less than 15 degrees throughout (the count restarts when it tips or loses the
  fingers).
- Pour: at least half of the spheres inside the bowl and the bottle held by at least 3
  fingertips. It starts with the bottle in the hand, reached at reset by running the side
  grasp expert on the bottle standing on the table (those steps are not part of the episode).

A starting condition that needs a skill done first is reached by running that skill's
expert through the robot (`DexSkillsSimEnv.run_expert`); only the robot is ever placed
directly, at poses without contact. Each task's `episode_length` is 1.5 x its expert's
longest run to success over seeds 0-49 (`benchmarks/bench_sim_skills.py --start 0`
prints it).
`is_success` is called once per env step (and at reset): tasks that need a duration or a
distance accumulate it there.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

import numpy as np

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.sim.robot_description import PALM_OFFSET
from lerobot_dexskills.sim.scene import BOTTLE, BOWL_HEIGHT, BOWL_RADIUS, N_SPHERES, PACKAGE, POUR_TARGET, SPONGE
from lerobot_dexskills.skills import skill

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

START_FLANGE = np.array([0.3, 0.0, 0.25])  # flange position of the setup pose (m)
_PARKED = {  # where objects a task does not use rest (x, y)
    SPONGE.name: (0.75, 0.45), PACKAGE.name: (0.75, -0.45), BOTTLE.name: (0.2, -0.45),
}  # fmt: skip
HOLD_STEPS = 20  # 1 s at 20 Hz: how long Lift with Grasp must hold the object up
GRASP_CONTACTS = 3  # fingertips on an object for it to count as held
MAX_TILT = np.deg2rad(15.0)  # the sponge must stay flatter than this while wiping
WIPE_DISTANCE = 0.08  # sponge travel along +x a wipe needs (m)
WIPE_CONTACTS = 2  # fingertips that must press on the sponge while it travels


class Task(abc.ABC):
    """One task: its skill, object, starting condition, success measure and episode length."""

    name: str
    object_name: str
    episode_length: int  # control steps: 1.5 x the expert's longest episode over 50 seeds

    @property
    def description(self) -> str:
        """The `task_description` LeRobot passes to policies: the skill's snake_case name, the
        one-skill plan the dexskills policy's plan mode reads from it."""
        return skill(self.name).name

    def expert(self) -> scripted.ScriptedController:
        """A fresh instance of the scripted expert this task is held to."""
        return scripted.CONTROLLERS[self.name]()

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        """Place objects (task object randomised) and the hand in the starting condition."""
        for name, (x, y) in _PARKED.items():
            if name != self.object_name:
                env.place_object(name, (x, y), yaw=0.0)
        x, y = 0.5 + rng.uniform(-0.05, 0.05), rng.uniform(-0.08, 0.08)
        # Long side facing the robot: the palm-down hand closes across the narrow side.
        env.place_object(self.object_name, (x, y), yaw=np.pi / 2 + rng.uniform(-0.05, 0.05))
        env.move_hand(START_FLANGE, scripted.PALM_DOWN, scripted.PRESHAPE)
        self.start_height = env.object_pos(self.object_name)[2]

    def raised(self, env: DexSkillsSimEnv) -> float:
        """How far the task object is above where it started (m)."""
        return float(env.object_pos(self.object_name)[2] - self.start_height)

    @abc.abstractmethod
    def is_success(self, env: DexSkillsSimEnv) -> bool:
        """Whether the task is achieved in the current simulator state (once per step)."""


class Reach(Task):
    name, object_name, episode_length = "reach", SPONGE.name, 12  # expert: at most 8 steps

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        goal = scripted.pregrasp_flange_pos(env.object_pos(self.object_name))
        return bool(np.linalg.norm(env.flange_pos() - goal) < 0.03 and not env.contacts().any())


class Grasp(Task):
    """Starts at the pre-grasp pose (after Reach)."""

    name, object_name, episode_length = "grasp", PACKAGE.name, 27  # expert: 18

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        super().reset(env, rng)
        env.move_hand(scripted.pregrasp_flange_pos(env.object_pos(self.object_name)), scripted.PALM_DOWN,
                      scripted.PRESHAPE)  # fmt: skip

    def held(self, env: DexSkillsSimEnv) -> bool:
        return env.fingertips_on(self.object_name) >= GRASP_CONTACTS and env.contacts().sum() >= GRASP_CONTACTS

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        return bool(self.held(env) and self.raised(env) > 0.01)


class LiftWithGrasp(Grasp):
    """Same start as Grasp (the grasp is part of the episode)."""

    name, episode_length = "lift_with_grasp", 62  # expert: 41

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        super().reset(env, rng)
        self.held_steps = 0

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        up = self.held(env) and self.raised(env) >= 0.05
        self.held_steps = self.held_steps + 1 if up else 0
        return self.held_steps >= HOLD_STEPS


class WipeForth(Task):
    """Starts with the straight fingers 5 mm above the sponge top (after PreTouch)."""

    name, object_name, episode_length = "wipe_forth", SPONGE.name, 62  # expert: at most 41

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        super().reset(env, rng)
        top = env.object_pos(self.object_name) + np.array([0, 0, SPONGE.size[2] / 2])
        env.move_hand(top + np.array([0, 0, PALM_OFFSET + scripted.WIPE_REACH + 0.005]), scripted.FINGERS_DOWN,
                      scripted.WIPE_HAND)  # fmt: skip
        self.travel, self._last_x = 0.0, None

    def tilt(self, env: DexSkillsSimEnv) -> float:
        """Angle between the sponge's up axis and the vertical (rad)."""
        return float(np.arccos(np.clip(env.object_rot(self.object_name)[2, 2], -1.0, 1.0)))

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        x = float(env.object_pos(self.object_name)[0])
        on = env.fingertips_on(self.object_name) >= WIPE_CONTACTS
        wiping = on and self.tilt(env) < MAX_TILT and abs(self.raised(env)) < 0.005
        if not wiping:
            self.travel, self._last_x = 0.0, None
            return False
        if self._last_x is not None:
            self.travel += max(x - self._last_x, 0.0)
        self._last_x = x
        return self.travel >= WIPE_DISTANCE


class Pour(Task):
    """Starts with the bottle lifted in a side grasp, reached by the side grasp expert."""

    name, object_name, episode_length = "pour", BOTTLE.name, 107  # expert: at most 71
    PREPARE_STEPS = 80  # budget of the grasp run at reset (it takes about 30)

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        for name, (x, y) in _PARKED.items():
            if name != self.object_name:
                env.place_object(name, (x, y), yaw=0.0)
        env.place_object(self.object_name, (0.42 + rng.uniform(-0.03, 0.03), rng.uniform(-0.04, 0.04)),
                         yaw=rng.uniform(-0.1, 0.1))  # fmt: skip
        grasp = scripted.SideGraspController()
        bottle = env.object_pos(self.object_name)
        flange = scripted.grasp_flange_pos(bottle, grasp.rot, grasp.point) + grasp.approach
        env.move_hand(flange, grasp.rot, scripted.PRESHAPE)
        self.start_height = bottle[2]
        env.run_expert(grasp, lambda: grasp.phase == "hold", self.PREPARE_STEPS)

    def spheres_in_bowl(self, env: DexSkillsSimEnv) -> int:
        """How many spheres lie inside the bowl's walls."""
        pos = np.array([env.object_pos(f"sphere_{i}") for i in range(N_SPHERES)])
        inside = np.linalg.norm(pos[:, :2] - np.array(POUR_TARGET), axis=1) < BOWL_RADIUS
        return int(np.sum(inside & (pos[:, 2] < BOWL_HEIGHT)))

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        held = env.fingertips_on(self.object_name) >= GRASP_CONTACTS
        return bool(held and self.spheres_in_bowl(env) >= N_SPHERES / 2)


TASKS: dict[str, type[Task]] = {t.name: t for t in (Reach, Grasp, LiftWithGrasp, WipeForth, Pour)}


def make_task(name: str) -> Task:
    """The task called `name`; a clear error lists the known ones."""
    try:
        return TASKS[name]()
    except KeyError:
        raise ValueError(f"unknown dexskills_sim task {name!r}; available: {sorted(TASKS)}") from None


__all__ = ["TASKS", "Task", "make_task"]
