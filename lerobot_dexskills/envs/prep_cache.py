"""`PrepCache`: the experts a task runs at reset, resumed where another task's run started alike.

A primitive task in a long-horizon context (`release_in_task_m_step5`) starts where that task's
first skills leave the scene, so its reset runs their experts first (`Task.reset`): in
`dexskills record --tasks all`, 62 % of the simulated steps. Tasks of one context share most of
those runs: on one seed, `pre_grasp_in_task_e_step2` and `grasp_in_task_e_step3` place the same
objects, put the robot in the same pose and run the same reach. The cache keeps the state at
every skill boundary a run reaches (simulator, robot, env and the expert chain's carry-over),
keyed by everything the run depended on when it started (`DexSkillsSimEnv.start_key`) and the
skills met so far. A later run that starts alike resumes from the furthest boundary it shares
and goes on exactly as it would have without the cache (tests compare episodes value for value).
An entry holds a copy of the simulator's data (~0.6 MB, `MujocoBackend.checkpoint`); past
`capacity` the least recently used go first.
"""

from __future__ import annotations

import itertools
from collections import OrderedDict
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
    from lerobot_dexskills.envs.sim_skill import ChainExpert
    from lerobot_dexskills.envs.tasks import Task


class Boundary(NamedTuple):
    """A run's state the moment the goal of its `done`-th skill was met, at `step`."""

    step: int
    env: tuple  # `DexSkillsSimEnv.boundary_state()`
    expert: tuple  # `ChainExpert.boundary_state()`


class PrepCache:
    """Skill boundaries of the runs at reset, by (start key, the skills so far); see module docstring."""

    def __init__(self, capacity: int = 1024):
        self.capacity = capacity
        self._boundaries: OrderedDict[tuple, Boundary] = OrderedDict()
        self.resumed_steps = 0  # steps not simulated again (for benchmarks)

    def clear(self) -> None:
        self._boundaries.clear()

    def __len__(self) -> int:
        return len(self._boundaries)

    def run(self, env: DexSkillsSimEnv, task: Task, expert: ChainExpert) -> int:
        """`env.run_expert(expert, judged by task, task.prep_budget)`, resumed from the furthest
        boundary a run with the same start reached within the budget. Returns the steps taken."""
        budget = task.prep_budget
        start = env.start_key(expert)
        skills = [(type(s).__name__, s.obj, s.lying) for s in task.chain]
        key = lambda done: (start, tuple(skills[:done]))  # noqa: E731
        first = 0  # the step resumed from (boundaries are kept from step 1 on: 0 means a fresh run)
        for done in range(len(skills), 0, -1):
            boundary = self._boundaries.get(key(done))
            if boundary is not None and boundary.step < budget:
                self._boundaries.move_to_end(key(done))
                env.restore_boundary_state(boundary.env)
                expert.resume(boundary.expert)
                task.advance_to(env, done)
                self.resumed_steps += boundary.step
                if done == len(skills):
                    return boundary.step
                first = boundary.step
                break
        steps = itertools.count(first)

        def judged() -> bool:
            """The task's judgement of this step, keeping each new boundary it reaches."""
            step = next(steps)
            if first and step == first:
                return False  # judged when the boundary was reached
            before = task.skills_done
            finished = task.is_success(env)
            if task.skills_done > before and step > 0:  # (at step 0 the start itself, already known)
                boundary = Boundary(step, env.boundary_state(), expert.boundary_state())
                self._keep(key(task.skills_done), boundary)
            return finished

        return first + env.run_expert(expert, judged, budget - first)

    def _keep(self, key: tuple, boundary: Boundary) -> None:
        self._boundaries[key] = boundary
        self._boundaries.move_to_end(key)
        while len(self._boundaries) > self.capacity:
            self._boundaries.popitem(last=False)


PREP_CACHE = PrepCache()  # the process's: every env shares it (keys include the robot's configuration)
