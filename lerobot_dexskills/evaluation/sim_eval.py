"""A policy on `dexskills_sim` tasks through LeRobot's own evaluation loop, with a per-skill trace.

`evaluate_in_sim` builds envs, policy and processors exactly as `lerobot-eval` does
(`make_env`, `make_policy`, `make_pre_post_processors`, `make_env_pre_post_processors`) and runs
LeRobot's `eval_policy_all` with rendering off (numbers; videos come from a separate short
rendered run, `render_episodes`). Success is the env's: a task succeeds when its skills' goals
are met in order (`observation.skills_done` reaches the plan's length).

Beside LeRobot's `eval_info.json` (unchanged) it writes `skills.json`: per episode, the plan,
success, the first skill whose goal was never met, and for each skill of the plan when the
policy entered it and when the env counted its goal met, from the policy's `current_skill`
(a dexskills policy; other policies get the env's side only) and the env's `skills_done`:
- early: the policy moved on before the env counted the skill done;
- late: the goal was met but the policy stayed on the skill more than `late_after_s`.
Faults (non-finite observations held by the policy) are counted per episode.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from lerobot.utils.constants import OBS_ENV_STATE

from lerobot_dexskills.envs.tasks import make_task
from lerobot_dexskills.layout import FPS
from lerobot_dexskills.policies.dexskills.configuration_dexskills import SKILLS_DONE
from lerobot_dexskills.skills import SKILLS

LATE_AFTER_S = 1.0
ENV_START = slice(7, 14)  # the object's pose at the episode's start in `environment_state`


@dataclass
class SkillTrace:
    skill: str
    entered_step: int | None  # first step the policy executed it (None: never reached)
    goal_step: int | None  # step the env counted its goal met (None: never)
    early: bool
    late: bool


@dataclass
class EpisodeTrace:
    task: str
    seed: int
    success: bool
    steps: int
    faults: int
    failed_skill: str | None
    skills: list[SkillTrace] = field(default_factory=list)


class _Tracer:
    """Wraps a policy's `reset` / `select_action` to log, per step and row, the skill it executes
    and the env's `skills_done` (LeRobot's rollout gives no per-step hook without video)."""

    def __init__(self, policy, inputs: bool = False) -> None:
        self.policy, self.rollouts, self.inputs = policy, [], inputs
        self._reset, self._select = policy.reset, policy.select_action
        policy.reset, policy.select_action = self.reset, self.select_action

    def reset(self) -> None:
        self._reset()
        self.rollouts.append({"skill": [], "done": [], "faults": [], "start": [], "inputs": []})

    def select_action(self, batch, **kwargs):
        action = self._select(batch, **kwargs)
        n = action.shape[0]
        current = getattr(self.policy, "current_skill", None) or []
        log = self.rollouts[-1]
        log["skill"].append([c.index for c in current] if len(current) == n else [-1] * n)
        done = batch.get(SKILLS_DONE)
        log["done"].append(torch.as_tensor(done).reshape(n, -1)[:, 0].cpu().numpy().tolist() if done is not None else [0] * n)
        log["faults"].append([c.faulted for c in current] if len(current) == n else [False] * n)
        env_state = batch.get(OBS_ENV_STATE)
        log["start"].append(env_state[:, ENV_START].cpu().numpy() if env_state is not None else np.zeros((n, 0)))
        if self.inputs:
            log["inputs"].append(self.policy.bank_inputs.cpu().numpy())
        return action

    def detach(self) -> None:
        self.policy.reset, self.policy.select_action = self._reset, self._select


def _episode_end(start: np.ndarray) -> int:
    """Steps of the row's episode: LeRobot's vector env resets a finished episode at once and the
    rollout goes on until every row is done; the new episode shows as a new start pose."""
    if start.shape[-1] == 0:
        return len(start)
    moved = np.flatnonzero(np.abs(start - start[0]).max(axis=-1) > 1e-6)
    return int(moved[0]) if len(moved) else len(start)


def _episode_trace(task: str, seed: int, plan: list[int], skills: np.ndarray, done: np.ndarray, faults: np.ndarray,
                   start: np.ndarray, success: bool, fps: int) -> EpisodeTrace:
    """One row of one rollout, cut at the episode's end. The policy never sees the observation
    after the final step, so on success the goals not yet counted were met at that step."""
    end = _episode_end(start)
    skills, done, faults = skills[:end], np.nan_to_num(done[:end]).astype(int), faults[:end]
    if success:
        done = np.r_[done, len(plan)]
    traces, failed = [], None
    pos_steps = {}  # plan position -> first step the policy was there (from the sequence it executed)
    pos = 0
    for t, s in enumerate(skills):
        while pos < len(plan) and s != plan[pos] and pos + 1 < len(plan) and s == plan[pos + 1]:
            pos += 1
        if s == plan[pos] and pos not in pos_steps:
            pos_steps[pos] = t
    for k, s in enumerate(plan):
        goal = int(np.argmax(done >= k + 1)) if (done >= k + 1).any() else None
        entered = pos_steps.get(k)
        left = pos_steps.get(k + 1)
        early = left is not None and (goal is None or left < goal)
        late = goal is not None and (left if left is not None else end) - goal > LATE_AFTER_S * fps and k + 1 < len(plan)
        traces.append(SkillTrace(SKILLS[s].name, entered, goal, bool(early), bool(late)))
        if goal is None and failed is None:
            failed = SKILLS[s].name
    return EpisodeTrace(task, seed, bool(success), end, int(faults.sum()), failed, traces)


def evaluate_in_sim(policy_path: str | Path, tasks: list[str], *, n_episodes: int, start_seed: int, output: str | Path,
                    batch_size: int = 1, policy_overrides: dict | None = None, videos: int = 0,
                    trace_inputs: bool = False, workers: int = 1) -> dict:
    """Evaluate the policy at `policy_path` on `tasks` (`dexskills_sim` names), n_episodes per task
    on seeds start_seed..: writes OUTPUT/eval_info.json (LeRobot's) and OUTPUT/skills.json, and
    returns {"per_task": {task: success rate}, "mean": rate, "episodes": [EpisodeTrace as dict]}.
    `policy_overrides` are config fields (`{"transition": "oracle"}`).
    `videos`: episodes per task LeRobot renders into OUTPUT/videos (0: rendering off, ~70 ms a frame).
    `trace_inputs` (a dexskills policy): the result also has "inputs", per episode the skill bank's
    inputs at each of its steps [steps, bank_in] (not written to skills.json).
    `workers` > 1: the tasks are shared among that many processes, each running `eval_policy_all`
    on one task at a time with its own policy (a task's episodes never depend on another task's);
    their infos are joined in task order into one of the same schema (`_joined_info`)."""
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    videos_dir = output / "videos" if videos else None
    args = (str(policy_path), n_episodes, start_seed, batch_size, policy_overrides or {}, videos, videos_dir, trace_inputs)
    if workers <= 1:
        info, rollouts = _evaluate(tasks, *args)
    else:
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        started = time.time()
        # One torch thread per worker: K workers with torch's default threads each oversubscribe
        # the cores, and the policy's small matmuls then wait on each other (measured: 6
        # long-horizon tasks: 99.7 s with 2 workers that way, 27.0 s with one thread each).
        with context.Pool(min(workers, len(tasks)), initializer=torch.set_num_threads, initargs=(1,)) as pool:
            parts = pool.starmap(_evaluate, [([task], *args) for task in tasks], chunksize=1)
        info = _joined_info([p[0] for p in parts], time.time() - started)
        rollouts = [r for p in parts for r in p[1]]
    rollouts_per_task = -(-n_episodes // batch_size)
    episodes, inputs, rates = [], [], {}
    for i, task_info in enumerate(info["per_task"]):
        task, successes = task_info["task_group"], task_info["metrics"]["successes"]
        rates[task] = float(np.mean(successes))
        plan = _env_plan(make_task(task))
        k = 0
        for log in rollouts[i * rollouts_per_task : (i + 1) * rollouts_per_task]:
            skills, done, faults, start = (np.asarray(log[x]) for x in ("skill", "done", "faults", "start"))
            for row in range(skills.shape[1]):
                if k < n_episodes:
                    episodes.append(asdict(_episode_trace(task, start_seed + k, plan, skills[:, row], done[:, row],
                                                          faults[:, row], start[:, row], bool(successes[k]), FPS)))
                    if trace_inputs:
                        inputs.append(np.asarray(log["inputs"])[: episodes[-1]["steps"], row])
                k += 1
    (output / "eval_info.json").write_text(json.dumps(info, indent=2))
    (output / "skills.json").write_text(json.dumps({"episodes": episodes}, indent=2))
    result = {"per_task": rates, "mean": float(np.mean(list(rates.values()))), "episodes": episodes}
    return result | {"inputs": inputs} if trace_inputs else result


def _evaluate(tasks: list[str], policy_path: str, n_episodes: int, start_seed: int, batch_size: int,
              policy_overrides: dict, videos: int, videos_dir: Path | None, trace_inputs: bool) -> tuple[dict, list[dict]]:
    """LeRobot's `eval_policy_all` on `tasks` in this process, envs, policy and processors built as
    `lerobot-eval` builds them: its info and the tracer's rollouts."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import eval_policy_all

    from lerobot_dexskills.envs.configs import DexSkillsSimEnvConfig
    from lerobot_dexskills.recording import quiet_robot

    env_cfg = DexSkillsSimEnvConfig(task=",".join(tasks))
    policy_cfg = PreTrainedConfig.from_pretrained(policy_path, cli_overrides=[f"--{k}={'null' if v is None else v}" for k, v in policy_overrides.items()])
    policy_cfg.pretrained_path, policy_cfg.device = Path(policy_path), "cpu"
    envs = make_env(env_cfg, n_envs=batch_size)
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    preprocessor, postprocessor = make_pre_post_processors(policy_cfg=policy_cfg, pretrained_path=policy_path,
                                                           preprocessor_overrides={"device_processor": {"device": "cpu"}})
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    tracer = _Tracer(policy, inputs=trace_inputs)
    try:
        with torch.no_grad(), quiet_robot():  # tasks run one after the other, in order (max_parallel_tasks=1)
            info = eval_policy_all(envs, policy, env_pre, env_post, preprocessor, postprocessor, n_episodes,
                                   max_episodes_rendered=videos, videos_dir=videos_dir, start_seed=start_seed)
    finally:
        tracer.detach()
        close_envs(envs)
    return info, tracer.rollouts


def _joined_info(infos: list[dict], seconds: float) -> dict:
    """One `eval_policy_all` info from the infos of single-task runs (each task its own group), in
    its schema: per-task and per-group entries as they are, "overall" over every episode as
    `eval_policy_all` aggregates it (NaN-ignoring means, success in percent), timed over `seconds`."""
    per_task = [t for info in infos for t in info["per_task"]]
    pooled = {k: [x for t in per_task for x in t["metrics"].get(k) or []] for k in ("sum_rewards", "max_rewards", "successes")}
    paths = {k: [p for info in infos for p in info["overall"].get(k, [])] for k in ("video_paths", "predicted_video_paths")}
    mean = lambda xs: float(np.nanmean(np.asarray(xs, dtype=float))) if xs else float("nan")  # noqa: E731
    n = len(pooled["sum_rewards"])
    overall = {"avg_sum_reward": mean(pooled["sum_rewards"]), "avg_max_reward": mean(pooled["max_rewards"]),
               "pc_success": mean(pooled["successes"]) * 100 if pooled["successes"] else float("nan"), "n_episodes": n,
               "eval_s": seconds, "eval_ep_s": seconds / max(1, n), **paths}
    return {"per_task": per_task, "per_group": {g: v for info in infos for g, v in info["per_group"].items()}, "overall": overall}


def _env_plan(task) -> list[int]:
    """The skill indices a `dexskills_sim` task consists of (one for a primitive task)."""
    from lerobot_dexskills.skills import skill

    names = getattr(task, "skills", None) or [task.name]
    return [skill(n).index for n in names]
