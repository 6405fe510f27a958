"""`dexskills record`: demonstrations of the `dexskills_sim` tasks by their scripted experts,
written as one LeRobot v3.0 dataset in the release's observation layout.

Episode k of a task runs the task's expert (`Task.expert()`) on a fresh `reset(seed=S+k)`
for at most the task's `episode_length` steps; an attempt whose `is_success` never turns
true is counted and discarded, never written. Frames go straight through
`LeRobotDataset.create` / `add_frame` / `save_episode` (LeRobot's `record_loop` sleeps to
keep real time), with the env's feature extractor reset by every `reset()`; with `workers` > 1
the attempts are simulated by that many processes and written by this one, in the same order
(the same dataset). Per frame:
`observation.state` (27), `observation.haptic_features` (83), `observation.environment_state`
(14), `observation.skills_done` (1), `action` (18: what the robot sent, after its safety
limits; with `action_noise` the expert's action as the safety would have sent it, while the
robot executes it perturbed: demonstrations that show how to recover), `task` (the env's task description: a primitive task's skill name, a long-horizon
task's name) and `skill.index` (the skill the expert is executing: for a long-horizon task,
the chain's current skill, which changes when the previous one's goal is met).

Output: written through `atomic_output` (staged, published by rename; an existing output is
replaced only with `overwrite`). Interrupted (Ctrl-C, SIGTERM) after at least one
demonstration, the episodes completed so far are finalised and published as a consistent,
loadable dataset (its card and report say "interrupted") and `RecordingInterrupted` is
raised; interrupted before any, nothing is written. The attempt in progress is dropped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset
from tqdm import tqdm

import lerobot_dexskills
from conversions.card import card_kwargs, write_card
from lerobot_dexskills.atomic_output import atomic_output
from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import TASKS
from lerobot_dexskills.lean_saves import lean_saves
from lerobot_dexskills.layout import FEATURE_LAYOUT_VERSION, FEATURE_NAMES, FPS, STATE_NAMES, versioned_features
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, ur5_allegro
from lerobot_dexskills.skills import skill

REPORT_FILE = "meta/dexskills_recording.json"  # the recording's counts, read back by the card and `push`
ROBOT_TYPE = "ur5_allegro"
_POSE = [f"object_{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]
_vector = lambda names, dtype="float32": {"dtype": dtype, "shape": (len(names),), "names": list(names)}  # noqa: E731
FEATURES = versioned_features({
    "observation.state": _vector(STATE_NAMES),
    "observation.haptic_features": _vector(FEATURE_NAMES),
    "observation.environment_state": _vector(_POSE + [f"start_{n}" for n in _POSE]),
    "observation.skills_done": _vector(["skills_done"]),
    "action": _vector(ACTION_KEYS),
    "skill.index": _vector(["skill_index"], "int64"),
})
_LAYOUT = """\
Per frame, at 20 fps (the release's observation layout, computed by `lerobot_dexskills.features`):
- `observation.state` (27) and `observation.haptic_features` (83): as in the converted release
  (names in `meta/info.json`; feature layout version on `observation.haptic_features`).
- `observation.environment_state` (14): the task object's position and (x, y, z, w) quaternion, then
  the same at the episode's start (what the success criteria compare against).
- `observation.skills_done` (1): how many of the task's skills have their goal met (0/1 for a skill).
- `action` (18): `[ΔEE (6), ΔFingertip (4x3)]` as the `ur5_allegro` robot sent it, after its safety limits.
- `skill.index`: 0-based paper index of the skill the expert is executing.
- `task`: the env's task description (a primitive task's skill snake_case name, a long-horizon
  task's name, e.g. `task K (package)`)."""


def task_groups() -> dict[str, list[str]]:
    """The names `--tasks` accepts beside task names: `skills` (the primitive tasks: every skill
    alone, from every start the long-horizon tasks give it), `long_horizon` (the others) and
    `all`, over the tasks that exist."""
    primitive = [t for t, task in TASKS.items() if task.primitive]
    return {"skills": primitive, "long_horizon": [t for t, task in TASKS.items() if not task.primitive], "all": list(TASKS)}


def resolve_tasks(text: str) -> list[str]:
    """A comma list of task names and group names -> task names, in order, without repeats."""
    groups, out = task_groups(), []
    parts = [p.strip() for p in text.split(",") if p.strip()]
    unknown = [p for p in parts if p not in TASKS and p not in groups]
    if not parts or unknown:
        raise ValueError(f"unknown task(s) {unknown or text!r}; expected names from {sorted(TASKS)} or {sorted(groups)}")
    for p in parts:
        out += [t for t in groups.get(p, [p]) if t not in out]
    if not out:
        raise ValueError(f"--tasks {text!r} names no task (the group is empty); available: {sorted(TASKS)}")
    return out


def parse_seed_range(text: str) -> range:
    """`A:B` -> the seeds A <= s < B."""
    try:
        start, stop = (int(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"seed range {text!r}: expected A:B with integers A < B") from None
    if start >= stop:
        raise ValueError(f"seed range {text!r}: expected A < B")
    return range(start, stop)


def check_seeds(seed: int, episodes: int, held_out: range | None) -> range:
    """The seeds a recording uses (S .. S+N-1 for every task); refused where they meet `held_out`."""
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    used = range(seed, seed + episodes)
    if held_out is not None and max(used.start, held_out.start) < min(used.stop, held_out.stop):
        raise ValueError(f"seeds {used.start}:{used.stop} overlap the held-out seeds {held_out.start}:{held_out.stop}; "
                         f"choose --seed >= {held_out.stop} or below {held_out.start - episodes + 1}")
    return used


@dataclass
class RecordingResult:
    output: Path
    counts: dict[str, dict[str, int]]  # task -> {"attempts", "successes"}
    frames: int
    seconds: float
    interrupted: bool = False
    seeds: range = field(default=range(0))

    def summary_json(self) -> dict:
        return {"tasks": self.counts}


class RecordingInterrupted(RuntimeError):
    """Ctrl-C / SIGTERM stopped the recording; `result` holds what was published (or None)."""

    def __init__(self, message: str, result: RecordingResult | None):
        super().__init__(message)
        self.result = result


def record_episode(env: DexSkillsSimEnv, task: str, seed: int, action_noise: float = 0.0) -> list[dict] | None:
    """One attempt of `task`'s expert from `reset(seed)` on `env` (an env of `task`): its
    frames if it succeeds from a start whose preceding skills met their goals, else None. A long-horizon expert hands from one skill's expert to
    the next when that skill's goal is met; each frame's `skill.index` is the skill executing.
    `action_noise` (module docstring): the robot executes the expert's action perturbed, and
    the frame's action is the expert's own, as the robot's safety would have sent it. `env` is
    built with `features_per_step=False`: the episode's haptic features come in one batch."""
    if env.task != task:
        raise ValueError(f"record_episode: the env runs {env.task!r}, not {task!r}")
    if env.features_per_step:
        raise ValueError("record_episode: the env computes features per step; make it with features_per_step=False")
    obs, info = env.reset(seed=seed, options={"action_noise": action_noise})
    if not env._task.prepared or info["is_success"]:  # a goal missed at reset, or (perturbed) already met: no start
        return None
    controller = env._task.expert()  # the chain of the task's skill experts (one for a primitive task)
    frames = []
    for _ in range(env._task.episode_length):
        action = controller.act(obs["agent_pos"], obs["environment_state"])
        index = skill(controller.skill).index  # the skill this action executes
        label = env.robot.safe_action(dict(zip(ACTION_KEYS, action.tolist(), strict=True))) if action_noise else None
        next_obs, _, terminated, _, info = env.step(env.perturbed(action))
        frames.append({
            "observation.state": obs["agent_pos"],
            "observation.environment_state": obs["environment_state"], "observation.skills_done": obs["skills_done"],
            "action": info["sent_action"] if label is None else np.array([label[k] for k in ACTION_KEYS], dtype=np.float32),
            "skill.index": np.array([index]), "task": env.task_description,
        })
        obs = next_obs
        if terminated:
            features = env.episode_haptic_features()  # of every observation: the frames' and the last one
            for frame, row in zip(frames, features[: len(frames)], strict=True):
                frame["observation.haptic_features"] = row
            return frames
    return None


_ENV: DexSkillsSimEnv | None = None  # per process: the env of the task this process simulated last


def _attempt(job: tuple[str, int, float]) -> list[dict] | None:
    """`record_episode` of one (task, seed, action_noise), on this process's env of the task
    (built when the task changes; `reset(seed)` depends on nothing that ran before)."""
    global _ENV
    task, seed, action_noise = job
    if _ENV is None or _ENV.task != task:
        close_attempt_env()
        _ENV = DexSkillsSimEnv(task, render_mode=None, features_per_step=False)
    with quiet_robot():
        return record_episode(_ENV, task, seed, action_noise)


def close_attempt_env() -> None:
    global _ENV
    if _ENV is not None:
        _ENV.close()
        _ENV = None


def attempts(tasks: list[str], seeds: range, action_noise: float = 0.0, workers: int = 1
             ) -> Iterator[tuple[str, int, list[dict] | None]]:
    """(task, seed, frames or None) of every attempt, tasks in order and each task's seeds in
    order, simulated by `workers` processes (1: this one). The result does not depend on
    `workers`: each attempt is a fresh `reset(seed)`; the processes run consecutive attempts
    of one task on one env (`imap`, a chunk per task) and hand them back in order."""
    jobs = [(task, s, action_noise) for task in tasks for s in seeds]
    if workers <= 1:
        try:
            for job in jobs:
                yield job[0], job[1], _attempt(job)
        finally:
            close_attempt_env()
        return
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])  # each worker starts with this module (and MuJoCo, LeRobot) imported
    with context.Pool(workers) as pool:
        for job, frames in zip(jobs, pool.imap(_attempt, jobs, chunksize=len(seeds)), strict=True):
            yield job[0], job[1], frames


def record(tasks: list[str], episodes: int, seed: int, output: Path | str, *, overwrite: bool = False,
           held_out: range | None = None, repo_id: str = "local/dexskills_sim", progress: bool = True,
           action_noise: float = 0.0, workers: int = 1) -> RecordingResult:
    """Record `episodes` attempts of each task into the dataset root `output` (module docstring),
    simulated by `workers` processes (the dataset is the same for any number)."""
    seeds = check_seeds(seed, episodes, held_out)
    if not 0.0 <= action_noise < 1.0:
        raise ValueError(f"--action-noise is a fraction of the per-step caps in [0, 1), got {action_noise}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    with quiet_robot():
        return _record(tasks, seeds, output, overwrite, held_out, repo_id, progress, action_noise, workers)


@contextlib.contextmanager
def quiet_robot() -> Iterator[None]:
    """The robot logs every safety intervention (a warning per step while the expert presses);
    during a recording the sent action, which is what is recorded, already shows them."""
    logger = logging.getLogger(ur5_allegro.__name__)
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _record(tasks: list[str], seeds: range, output: Path | str, overwrite: bool, held_out: range | None, repo_id: str,
            progress: bool, action_noise: float, workers: int) -> RecordingResult:
    episodes = len(seeds)
    counts = {t: {"attempts": 0, "successes": 0} for t in tasks}
    start, interrupted, frames = time.perf_counter(), False, 0
    inputs = [Path(lerobot_dexskills.__file__).parent]  # the package (scene, experts) the recording runs
    with atomic_output(output, inputs, overwrite=overwrite, tool="dexskills record") as stage:
        dataset = LeRobotDataset.create(repo_id, FPS, features=FEATURES, root=stage, robot_type=ROBOT_TYPE,
                                        use_videos=False)  # fmt: skip
        bar = tqdm(total=len(tasks) * episodes, desc="recording", unit="attempt", disable=not progress)
        try:
            with lean_saves(dataset):
                for task, _, demo in attempts(tasks, seeds, action_noise, workers):
                    counts[task]["attempts"] += 1
                    if demo is not None:
                        for frame in demo:
                            dataset.add_frame(frame)
                        dataset.save_episode()
                        counts[task]["successes"] += 1
                        frames += len(demo)
                    bar.update()
                    bar.set_postfix(task=task, demos=dataset.num_episodes)
        except (KeyboardInterrupt, SystemExit):
            interrupted = True
            dataset.clear_episode_buffer()
            if dataset.num_episodes == 0:
                raise RecordingInterrupted("interrupted before any demonstration was recorded; nothing was written", None) from None
        finally:
            bar.close()
        dataset.finalize()
        result = RecordingResult(Path(output), counts, frames, time.perf_counter() - start, interrupted, seeds)
        report = {"tasks": counts, "episodes_per_task": episodes, "seeds": [seeds.start, seeds.stop],
                  "held_out_seeds": [held_out.start, held_out.stop] if held_out else None, "interrupted": interrupted,
                  "action_noise": action_noise,
                  "feature_layout_version": FEATURE_LAYOUT_VERSION, "frames": frames}
        (stage / REPORT_FILE).write_text(json.dumps(report, indent=2))
        write_card(dataset.meta, recording_card_kwargs(stage))
    if interrupted:
        raise RecordingInterrupted(f"interrupted: {output} holds the {sum(c['successes'] for c in counts.values())} "
                                   "demonstrations completed so far", result)
    return result


def recording_card_kwargs(root: Path) -> dict:
    """Card arguments for a recorded dataset, built from its own recording report."""
    report = json.loads((Path(root) / REPORT_FILE).read_text())
    if "teleoperator" in report:  # `dexskills record --teleop.type=...` (teleop_recording)
        return _teleop_card_kwargs(report)
    rows = ["| task | attempts | successes (episodes) |", "|---|---|---|"]
    rows += [f"| `{t}` | {c['attempts']} | {c['successes']} |" for t, c in report["tasks"].items()]
    a, b = report["seeds"]
    body = (f"{sum(c['successes'] for c in report['tasks'].values())} demonstrations ({report['frames']} frames): "
            f"attempt k of each task ran its scripted expert from `reset(seed={a}+k)`, seeds {a}..{b - 1}"
            + (f" (held out: {report['held_out_seeds'][0]}..{report['held_out_seeds'][1] - 1})" if report["held_out_seeds"] else "")
            + "; failed attempts were discarded."
            + (" **Interrupted**: only the attempts counted below ran." if report["interrupted"] else "")
            + "\n\n" + "\n".join(rows))
    provenance = ("Recorded with [lerobot-dexskills](https://github.com/ARQ-CRISP/DexSkills) (`dexskills record`) in the "
                  "MuJoCo simulation of the DexSkills setup (UR5 + Allegro hand + 4 tactile fingertips), after Mao, "
                  "Giudici et al., *DexSkills*. Scripted experts, not teleoperation.")
    return card_kwargs("DexSkills simulated demonstrations", body, provenance=provenance, layout=_LAYOUT)


_TELEOP_LAYOUT = """\
Per frame, at 20 fps, in real time:
- `observation.state` (27) and `observation.haptic_features` (83): the release's layout (names in
  `meta/info.json`), computed by `lerobot_dexskills.features` from the robot's observation.
- `action` (18): `[ΔEE (6), ΔFingertip (4x3)]` as the `ur5_allegro` robot sent it, after its safety limits.
- `skill.index`: the 0-based paper index of the skill given at recording (-1: none given).
- `task`: the task description given at recording."""


def _teleop_card_kwargs(report: dict) -> dict:
    task, counts = next(iter(report["tasks"].items()))
    body = (f"{counts['successes']} teleoperated episodes ({report['frames']} frames) of `{task}` from the "
            f"`{report['teleoperator']}` teleoperator on the `{report['robot_backend']}` backend."
            + (" **Interrupted**: only the completed episodes are here." if report["interrupted"] else ""))
    provenance = ("Recorded with [lerobot-dexskills](https://github.com/ARQ-CRISP/DexSkills) (`dexskills record "
                  "--teleop.type=...`) on the DexSkills setup (UR5 + Allegro hand + 4 tactile fingertips), after Mao, "
                  "Giudici et al., *DexSkills*.")
    return card_kwargs("DexSkills teleoperated demonstrations", body, provenance=provenance, layout=_TELEOP_LAYOUT)


def write_summary(path: Path | str, result: RecordingResult) -> None:
    """`{"tasks": {name: {"attempts", "successes"}}}`, written whole or not at all."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(result.summary_json(), indent=2) + "\n")
    os.replace(tmp, path)

