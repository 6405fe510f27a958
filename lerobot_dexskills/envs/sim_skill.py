"""`SimSkill`: one skill of the simulator, its scripted expert and its goal in one place.

A skill's goal must be checkable wherever the previous skill of a chain left the scene, so
`begin()` snapshots the reference state (object pose, contacts) when the skill starts and
`met()` judges the goal against it, on the object or the hand only, never on time or the
expert's progress. `met()` is called once per control step while the skill runs: goals
that need a duration or a distance accumulate it there. The same instance type serves the
primitive task named after the skill and every long-horizon task that uses it
(`envs.tasks`). Skill groups register their skills in `SIM_SKILLS` (`envs.grasp_skills`,
`envs.touch_skills`, `envs.orient_skills`, `envs.pour_skills`).
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.envs.reorient import ReorientController, hand_pose
from lerobot_dexskills.envs.scripted import ScriptedController
from lerobot_dexskills.sim.scene import BOTTLE, OBJECTS, TABLE_TOP

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

# How the hand is held: grasping (palm down from above; beside the upright bottle, palm
# facing +x), palm down from above whatever the object ("top": the bottle lying on its side,
# before a flip stands it up) or fingers down (touching and wiping from above). A task's
# start pose follows its first skill; a chain turns the wrist between skills that differ
# (`envs.reorient`).
HandPose = Literal["palm_down", "top", "fingers_down"]
AT_REST = 0.01  # object speed below which it is at rest (m/s)
GRASP_CONTACTS = 3  # fingertips on an object for it to count as held
POSE_TOL = 0.02  # position tolerance of the pose skills (m)


class SimSkill(abc.ABC):
    """One skill on one object: `expert()` demonstrates it, `met()` says it happened."""

    name: ClassVar[str]
    object_name: ClassVar[str]  # the object of the primitive task named after the skill
    after: ClassVar[str | None] = None  # the skill that naturally precedes it (its primitive task's start)
    hand: HandPose = "palm_down"  # how it holds the hand (an instance on the lying bottle: "top")
    objects: ClassVar[tuple[str, ...]] = tuple(o.name for o in OBJECTS)  # the objects it exists for
    steps: ClassVar[int]  # its expert's longest run to the goal in any task (bench_sim_skills, 50 seeds)
    flips: ClassVar[bool] = False  # it turns its object over: a chain with it starts with the object unturned
    turns_wrist: ClassVar[bool] = False  # it leaves the wrist turned from `hand`: the next skill turns it first (flip)

    def __init__(self, object_name: str, lying: bool = False):
        """`lying`: the bottle lies on its side while this skill runs (a flip comes later in
        its chain, or this is the flip): grasps then come from above (`hand` "top")."""
        self.obj = object_name
        self.lying = lying and object_name == BOTTLE.name
        if self.lying and self.hand == "palm_down":
            self.hand = "top"
        self.half_height = next(o for o in OBJECTS if o.name == object_name).size[2] / 2

    @property
    def hand_after(self) -> str:
        """The hand it leaves: its own, unless it turns the wrist (then never another skill's)."""
        return f"{self.hand}, turned" if self.turns_wrist else self.hand

    def begin(self, env: DexSkillsSimEnv) -> None:
        """Snapshot the state the goal is judged against: the skill starts now."""
        self.ref_pos, self.ref_rot = env.object_pos(self.obj), env.object_rot(self.obj)
        self.ref_flange = env.flange_pos()

    @abc.abstractmethod
    def met(self, env: DexSkillsSimEnv) -> bool:
        """Whether the goal is met in the current state (called once per control step)."""

    @abc.abstractmethod
    def expert(self, rng: np.random.Generator | None = None) -> ScriptedController:
        """A fresh scripted expert for this skill on `self.obj`."""

    # --- measurements the goals share --------------------------------------------------
    def raised(self, env: DexSkillsSimEnv) -> float:
        """How far the object is above where it was when the skill began (m)."""
        return float(env.object_pos(self.obj)[2] - self.ref_pos[2])

    def gap(self, env: DexSkillsSimEnv) -> float:
        """Height of the object's bottom above the table (m), for an object lying flat."""
        return float(env.object_pos(self.obj)[2] - self.half_height - TABLE_TOP)

    def tilt(self, env: DexSkillsSimEnv) -> float:
        """Angle between the object's z axis and the vertical, either way up (rad): a flipped
        sponge lies flat face down."""
        return float(np.arccos(np.clip(abs(env.object_rot(self.obj)[2, 2]), 0.0, 1.0)))

    def held(self, env: DexSkillsSimEnv, contacts: int = GRASP_CONTACTS) -> bool:
        """At least `contacts` fingertips on the object, as the sim and the robot's flags see it."""
        return env.fingertips_on(self.obj) >= contacts and env.contacts().sum() >= contacts

    def free(self, env: DexSkillsSimEnv) -> bool:
        """No fingertip touches anything."""
        return not env.contacts().any() and env.fingertips_on(self.obj) == 0

    def speed(self, env: DexSkillsSimEnv) -> float:
        """The object's linear speed (m/s)."""
        joint = env.sim.model.joint(f"{self.obj}_free")
        return float(np.linalg.norm(env.sim.data.qvel[joint.dofadr[0] : joint.dofadr[0] + 3]))


SIM_SKILLS: dict[str, type[SimSkill]] = {}


def register(cls: type[SimSkill]) -> type[SimSkill]:
    """Class decorator: the skill exists in the simulator under `cls.name`."""
    SIM_SKILLS[cls.name] = cls
    return cls


class ChainExpert(ScriptedController):
    """The experts of a task's skills in order, each handing over to the next when its
    goal is met (the task's own goal check, `progress()`, i.e. `skills_done`); between
    skills that hold the hand differently the next expert turns the wrist first
    (`envs.reorient`). The robot state has no flange orientation: the chain integrates the
    rotations it commands from `flange_rot` (where the hand started) and hands the result
    to each expert (`ScriptedController.flange_rot`), as a teleoperator knows how their
    wrist is turned. `skill` names the skill being executed: what recordings write as
    `skill.index`."""

    first_phase = "chain"

    def __init__(self, skills: list[SimSkill], progress: Callable[[], int], flange_rot: np.ndarray,
                 rng: np.random.Generator | None = None, start_hand: str | None = None):  # fmt: skip
        self.skills, self.progress, self.rng = skills, progress, rng
        self.start_hand = start_hand or skills[0].hand  # how the hand is held when the chain starts
        super().__init__()
        self.flange_rot = np.array(flange_rot, dtype=float)

    def reset(self) -> None:
        super().reset()
        self.k, self.current = -1, None

    @property
    def skill(self) -> str:
        return self.skills[max(self.k, 0)].name

    def boundary_state(self) -> tuple:
        """All that carries over once skill `k`'s goal is met (its expert is then replaced): the
        skill index, the integrated wrist orientation and the random state, for `resume`."""
        return self.k, self.flange_rot.copy(), None if self.rng is None else self.rng.bit_generator.state

    def resume(self, state: tuple) -> None:
        """Continue from `boundary_state()` of a chain that starts with the same skills."""
        self.k, flange_rot, rng_state = state
        self.flange_rot, self.current = flange_rot.copy(), None
        if rng_state is not None:
            self.rng.bit_generator.state = rng_state

    def act(self, state: np.ndarray, object_pose: np.ndarray) -> np.ndarray:
        k = min(self.progress(), len(self.skills) - 1)
        if k != self.k:
            self.k, self.current = k, self.skills[k].expert(self.rng)
            before, now = self.skills[k - 1].hand_after if k else self.start_hand, self.skills[k].hand
            if before != now:  # the wrist turns and the hand reshapes first
                self.current = ReorientController(self.flange_rot, *hand_pose(now, self.skills[k].obj),
                                                  then=self.current, rng=self.rng)  # fmt: skip
        self.current.flange_rot = self.flange_rot
        action = self.current.act(state, object_pose)
        self.flange_rot = Rotation.from_rotvec(action[3:6]).as_matrix() @ self.flange_rot
        return action

    def _act(self, action, ee_pos, contact, pose) -> None:  # act() delegates whole
        raise NotImplementedError
