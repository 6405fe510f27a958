"""The first `dexskills_sim` tasks, named after the paper's skills (`lerobot_dexskills.skills`).

Each task sets a starting condition (the paper starts some skills from "pre-established
verified conditions"), randomises the object pose from the episode seed, and measures
success. The thresholds are the issue's: Reach within 3 cm of the pre-grasp pose; Grasp
with all four fingertips in contact and the object off the table; Lift with Grasp the
object raised by 5 cm (both on the package: the sponge's soft contact lets it creep out
of a fingertip grasp); Wipe Forth with sponge contact kept over 8 cm of travel; Pour with
the bottle tilted past horizontal over the target and spheres out of the bottle.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

import numpy as np

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.sim.scene import BOTTLE, N_SPHERES, PACKAGE, POUR_TARGET, SPONGE
from lerobot_dexskills.skills import skill

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

START_FLANGE = np.array([0.3, 0.0, 0.25])  # flange position of the setup pose (m)
_PARKED = {  # where objects a task does not use rest (x, y)
    SPONGE.name: (0.75, 0.45), PACKAGE.name: (0.75, -0.45), BOTTLE.name: (0.2, -0.45),
}  # fmt: skip


class Task(abc.ABC):
    """One task: its skill, object, starting condition and success measure."""

    name: str
    object_name: str

    @property
    def description(self) -> str:
        """The `task_description` LeRobot passes to policies: the skill's snake_case name, the
        one-skill plan the dexskills policy's plan mode reads from it."""
        return skill(self.name).name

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

    @abc.abstractmethod
    def is_success(self, env: DexSkillsSimEnv) -> bool:
        """Whether the task is achieved in the current simulator state."""


class Reach(Task):
    name, object_name = "reach", SPONGE.name

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        goal = scripted.pregrasp_flange_pos(env.object_pos(self.object_name))
        return bool(np.linalg.norm(env.flange_pos() - goal) < 0.03)


class Grasp(Task):
    """Starts at the pre-grasp pose (after Reach); held = all four contacts, object lifted 1 cm."""

    name, object_name = "grasp", PACKAGE.name

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        super().reset(env, rng)
        env.move_hand(scripted.pregrasp_flange_pos(env.object_pos(self.object_name)), scripted.PALM_DOWN,
                      scripted.PRESHAPE)  # fmt: skip

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        lifted = env.object_pos(self.object_name)[2] - self.start_height > 0.01
        return bool(env.contacts().all() and lifted)


class LiftWithGrasp(Grasp):
    """Same start as Grasp (the grasp is part of the episode); success at a 5 cm lift."""

    name = "lift_with_grasp"

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        return bool(env.object_pos(self.object_name)[2] - self.start_height >= 0.05)


class WipeForth(Task):
    """Starts touching the sponge top, fingers down; success: 8 cm of travel in contact."""

    name, object_name = "wipe_forth", SPONGE.name

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        super().reset(env, rng)
        from lerobot_dexskills.sim.robot_description import PALM_OFFSET

        top = env.object_pos(self.object_name) + np.array([0, 0, SPONGE.size[2] / 2])
        hand = np.zeros(16)
        hand[12] = 1.39  # thumb folded under the palm, out of the way
        reach = 0.133 + 0.012  # straight fingers: palm to fingertip sphere bottom (m)
        env.move_hand(top + np.array([0, 0, PALM_OFFSET + reach - 0.003]), scripted.FINGERS_DOWN, hand)
        self.travel, self._last = 0.0, None

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        touching = env.touching(self.object_name)
        pos = env.flange_pos()[:2]
        if touching and self._last is not None:
            self.travel += float(np.linalg.norm(pos - self._last))
        elif not touching:
            self.travel = 0.0
        self._last = pos if touching else None
        return self.travel >= 0.08


class Pour(Task):
    """Starts with the bottle held upright in a side grasp (the grasp weld on); success:
    bottle axis below horizontal, its mouth over the target, half the spheres out."""

    name, object_name = "pour", BOTTLE.name

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        super().reset(env, rng)
        hold = np.array([POUR_TARGET[0] - 0.1, POUR_TARGET[1] + rng.uniform(-0.03, 0.03), 0.25])
        flange = scripted.grasp_flange_pos(hold, scripted.SIDE_GRASP, scripted.BOTTLE_GRASP_POINT)
        env.move_hand(flange, scripted.SIDE_GRASP, scripted.PRESHAPE)
        env.hold_bottle(hold)

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        axis = env.object_rot(self.object_name)[:, 2]
        mouth = env.object_pos(self.object_name) + axis * BOTTLE.size[2] / 2
        over = np.linalg.norm(mouth[:2] - np.array(POUR_TARGET)) < 0.12
        return bool(axis[2] < 0 and over and env.spheres_out() >= N_SPHERES / 2)


TASKS: dict[str, type[Task]] = {t.name: t for t in (Reach, Grasp, LiftWithGrasp, WipeForth, Pour)}


def make_task(name: str) -> Task:
    """The task called `name`; a clear error lists the known ones."""
    try:
        return TASKS[name]()
    except KeyError:
        raise ValueError(f"unknown dexskills_sim task {name!r}; available: {sorted(TASKS)}") from None


__all__ = ["TASKS", "Task", "make_task"]
