"""The `dexskills_sim` tasks, built from the taxonomy (`lerobot_dexskills.skills`) and the
skills the simulator has (`envs.sim_skill.SIM_SKILLS`): no second table.

A task is an object, a start condition and skills in order; `skills_done` counts the
skills whose goal was met, in order (each goal judged from the state its skill began in),
and the task succeeds when it reaches the plan's length. Success is never on time or the
expert's progress.

- Primitive task (named after a skill, e.g. `grasp`): the skill on its object, started
  from the state its natural preceding skills leave (`SimSkill.after`, e.g. reach and
  pre_grasp before grasp), reached by running their experts at reset (those steps are not
  part of the episode). Objects are never teleported into the hand; only the robot is
  placed, at a pose without contact, before those experts run.
- Primitive task in a context (`grasp_bottle`, `pre_grasp_in_task_k_step2`): the same skill on
  another object (its natural preceding skills run first) or from where a long-horizon task
  below gives it (that task's start and its skills before this one run first, by their
  experts): each skill is demonstrated from every start the long-horizon tasks give it, a
  wrist turn included where the skill before it holds the hand differently. Its
  description is the skill's name, as the plain primitive's.
- Long-horizon task `task_a` ... `task_t`: `skills.TASKS[letter]`, its object, its skills,
  started likewise from what its first skill's preceding skills leave (J and M start with
  a grasp, O and T with a lift, H shakes a lifted package).

A task exists when every skill of it exists for its object. `episode_length` is 1.5 x the sum of its skills' expert durations (`SimSkill.steps`, and
`reorient.STEPS` for each wrist turn between them).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from lerobot_dexskills import skills as taxonomy
from lerobot_dexskills.envs import grasp_skills, orient_skills, pour_skills, touch_skills  # noqa: F401  (register the skills)
from lerobot_dexskills.envs import reorient, scripted
from lerobot_dexskills.envs.grasp_skills import START_FLANGE, grasp_pose
from lerobot_dexskills.envs.sim_skill import SIM_SKILLS, ChainExpert, SimSkill
from lerobot_dexskills.sim.scene import BOTTLE, PACKAGE, SPONGE

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

_PARKED = {  # where objects a task does not use rest (x, y)
    SPONGE.name: (0.75, 0.45), PACKAGE.name: (0.75, -0.45), BOTTLE.name: (0.2, -0.45),
}  # fmt: skip
SIDE_START = np.array([-0.05, 0.0, 0.03])  # the side start pose, from the bottle's side pre-grasp pose (m)


def preceding(name: str) -> list[str]:
    """The skills that naturally precede skill `name`, first first (its `after` chain)."""
    before = SIM_SKILLS[name].after
    return [*preceding(before), before] if before else []


def _expert_steps(skills: list[str], turns: int) -> int:
    """The experts' longest run through `skills` (`SimSkill.steps`) with `turns` wrist turns
    (`reorient.STEPS` each) between them."""
    return sum(SIM_SKILLS[s].steps for s in skills) + turns * reorient.STEPS


class Task:
    """One task: object, start condition (`prep` skills run at reset), skills, success."""

    def __init__(self, name: str, description: str, object_name: str, skills: tuple[str, ...],
                 prep: tuple[str, ...] | None = None):
        self.name, self.description, self.object_name = name, description, object_name
        self.skills = list(skills)
        self.primitive = len(skills) == 1 and not name.startswith("task_")
        # The skills run at reset: `prep`, or those naturally before the first skill.
        self.prep = list(prep) if prep is not None else preceding(skills[0])
        chain = [*self.prep, *skills]
        # The spheres lie in the object the task pours from, else in the bottle.
        self.container = object_name if "pour" in chain else BOTTLE.name
        # Up to a flip in the chain, the object is still to be flipped (the bottle lies on its side).
        flip = next((i for i, s in enumerate(chain) if SIM_SKILLS[s].flips), -1)
        self.to_flip = [i <= flip for i in range(len(chain))]
        skill_chain = [SIM_SKILLS[s](object_name, lying) for s, lying in zip(chain, self.to_flip, strict=True)]
        # The wrist turns before skill i where the hand skill i-1 leaves differs from skill i's.
        turns = [False] + [a.hand_after != b.hand for a, b in zip(skill_chain, skill_chain[1:])]
        n = len(self.prep)
        self.episode_length = math.ceil(1.5 * _expert_steps(self.skills, sum(turns[n:])))
        self.prep_budget = 2 * _expert_steps(self.prep, sum(turns[:n]))  # steps the prep may take at reset
        self.hand = skill_chain[0].hand  # the hand the robot starts with
        self.start_hand = skill_chain[n - 1].hand_after if n else self.hand  # ... and holds as the episode starts

    def reset(self, env: DexSkillsSimEnv, rng: np.random.Generator) -> None:
        """Place the objects (the task's randomised) and the robot, run the preceding skills'
        experts, and begin the first skill."""
        for name, (x, y) in _PARKED.items():
            if name != self.object_name:
                env.place_object(name, (x, y), yaw=0.0)
        if self.object_name == BOTTLE.name and self.to_flip[0]:
            # On its side, mouth towards -y: standing it up rolls the wrist so that a quarter
            # turn about the vertical reaches the side grasp; it then stands clear of the bowl.
            env.place_object(self.object_name, (0.45 + rng.uniform(-0.03, 0.03), 0.06 + rng.uniform(-0.04, 0.04)),
                             yaw=np.pi + rng.uniform(-0.05, 0.05), lying=True)  # fmt: skip
        elif self.object_name == BOTTLE.name:  # standing: the side grasp
            env.place_object(self.object_name, (0.42 + rng.uniform(-0.03, 0.03), rng.uniform(-0.04, 0.04)),
                             yaw=rng.uniform(-0.1, 0.1))  # fmt: skip
        else:  # long side facing the robot: the palm-down hand closes across the narrow side
            # One to flip lies left of centre: stood on its end it swings 9 cm towards the bowl.
            y = rng.uniform(0.0, 0.08) if self.to_flip[0] else rng.uniform(-0.08, 0.08)
            env.place_object(self.object_name, (0.5 + rng.uniform(-0.05, 0.05), y),
                             yaw=np.pi / 2 + rng.uniform(-0.05, 0.05))  # fmt: skip
        env.fill(self.container)
        self._place_robot(env)
        self._expert_seed = int(rng.integers(2**31))
        prep_rng = np.random.default_rng(int(rng.integers(2**31)))
        self._flange_rot = reorient.hand_pose(self.hand, self.object_name)[0]
        self.prepared = True  # whether every preceding skill met its goal (else the start is off)
        if self.prep:  # the preceding skills' chain, judged as an episode's is
            self._begin_chain(env, self.prep, self.to_flip[: len(self.prep)])
            expert = ChainExpert(self.chain, lambda: self.skills_done, self._flange_rot, prep_rng)
            self.prepared = env.run_prep(self, expert) < self.prep_budget
            self._flange_rot = expert.flange_rot  # where the chain left the wrist
        self._begin_chain(env, self.skills, self.to_flip[len(self.prep) :])

    def _begin_chain(self, env: DexSkillsSimEnv, names: list[str], lying: list[bool]) -> None:
        self.chain: list[SimSkill] = [SIM_SKILLS[s](self.object_name, y) for s, y in zip(names, lying, strict=True)]
        self.skills_done = 0
        self.chain[0].begin(env)

    def _place_robot(self, env: DexSkillsSimEnv) -> None:
        """The robot's start pose (no contact): the setup pose, or beside the bottle."""
        if self.hand == "fingers_down":
            # The arm branch of the palm-down setup pose, which chains turn the wrist back to.
            env.move_hand(START_FLANGE, scripted.FINGERS_DOWN, scripted.WIPE_HAND, turned_from=scripted.PALM_DOWN)
        elif self.object_name == BOTTLE.name and self.hand == "palm_down":
            approach = grasp_pose(env, BOTTLE.name) + scripted.SIDE_APPROACH
            env.move_hand(approach + SIDE_START, scripted.SIDE_GRASP, scripted.PRESHAPE)
        else:
            env.move_hand(START_FLANGE, scripted.PALM_DOWN, scripted.PRESHAPE)

    @property
    def current(self) -> SimSkill:
        """The skill being judged (the last one once all are done)."""
        return self.chain[min(self.skills_done, len(self.chain) - 1)]

    def is_success(self, env: DexSkillsSimEnv) -> bool:
        """Judge the current skill's goal (once per step); the next skill begins when it is met."""
        if self.skills_done < len(self.chain) and self.chain[self.skills_done].met(env):
            self.advance_to(env, self.skills_done + 1)
        return self.skills_done == len(self.chain)

    def advance_to(self, env: DexSkillsSimEnv, done: int) -> None:
        """`done` skills have their goal met: the next one (if any) begins now."""
        self.skills_done = done
        if done < len(self.chain):
            self.chain[done].begin(env)

    def expert(self) -> ChainExpert:
        """The scripted expert of this episode (call after reset): the skills' experts in
        order, each handing over when its goal is met; `.skill` names the one executing."""
        return ChainExpert(self.chain, lambda: self.skills_done, self._flange_rot, np.random.default_rng(self._expert_seed),
                           start_hand=self.start_hand)


def _available() -> dict[str, tuple[str, str, tuple[str, ...], tuple[str, ...] | None]]:
    """name -> (description, object, skills, skills run at reset; None: the natural ones) of every
    task the simulator can run."""
    long_horizon = {f"task_{letter.lower()}": (f"task {letter} ({t.object})", t.object, t.skills, None)
                    for letter, t in taxonomy.TASKS.items()  # names the task, never its skills (a policy must find them)
                    if all(s in SIM_SKILLS and t.object in SIM_SKILLS[s].objects for s in t.skills)}
    # Every start a long-horizon task gives a skill: its object and everything run before it there.
    starts: dict[tuple[str, str, tuple[str, ...]], str] = {}  # (skill, object, prep) -> the first task step giving it
    for name, (_, obj, chain, _) in long_horizon.items():
        for i, s in enumerate(chain):
            starts.setdefault((s, obj, (*preceding(chain[0]), *chain[:i])), f"{name}_step{i + 1}")
    out = {}
    for s in (s.name for s in taxonomy.SKILLS if s.name in SIM_SKILLS):
        # A primitive task's description is the skill's name: the one-skill plan policies read.
        out[s] = (s, SIM_SKILLS[s].object_name, (s,), None)
        for (_, obj, prep), task in sorted((k, v) for k, v in starts.items() if k[0] == s):
            if prep == tuple(preceding(s)):
                if obj != SIM_SKILLS[s].object_name:
                    out[f"{s}_{obj}"] = (s, obj, (s,), None)
            else:
                out[f"{s}_in_{task}"] = (s, obj, (s,), prep)
    return {**out, **long_horizon}


_SPECS = _available()
TASKS: dict[str, Task] = {name: Task(name, *spec) for name, spec in _SPECS.items()}  # read-only: episodes use make_task


def make_task(name: str) -> Task:
    """A fresh task called `name`; a clear error lists the known ones."""
    if name not in TASKS:
        raise ValueError(f"unknown dexskills_sim task {name!r}; available: {sorted(TASKS)}")
    return Task(name, *_SPECS[name])


__all__ = ["TASKS", "Task", "make_task"]
