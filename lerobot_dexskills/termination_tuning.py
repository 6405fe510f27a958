"""`dexskills tune-termination`: the termination heads refit on the skill bank's own executions.

The heads first learn from the experts' demonstrations, where a skill's goal is met on its
episode's last frame. The bank does not move as the expert does: it reaches the goal later
(a wipe slower, a lift that takes longer to settle) or from elsewhere, and a head that learned
the expert's timing ends the bank's skill before its goal (the closed loop's automatic
transitions, README). Here the bank runs each primitive task (one skill from one of its
starts; the env ends the episode when the goal is met) in LeRobot's evaluation loop, on seeds
disjoint from evaluation; every frame's inputs are kept with its time left to the goal:
exact where the goal was met, a lower bound where the episode ran out (only predicting less is
penalised), capped at `TIME_LEFT_CAP_S` as in training. The heads are fine-tuned on those frames
to predict a high quantile of the time left (`QUANTILE`), everything else in the checkpoint is
copied unchanged.

The report (`termination_tuning.json` in the output) compares the heads before and after on the
rollouts they were fit on and on held-out ones (every `HOLDOUT_EVERY`-th): the loss, and where the head would
first end the skill (predicted time left under the config's `termination_left_s` on
`termination_frames` frames in a row, as acting does) against the frame whose action met the goal.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lerobot_dexskills.atomic_output import atomic_output
from lerobot_dexskills.envs.tasks import TASKS
from lerobot_dexskills.evaluation.sim_eval import evaluate_in_sim
from lerobot_dexskills.policies.dexskills.modeling_dexskills import TIME_LEFT_CAP_S, DexSkillsPolicy
from lerobot_dexskills.recording import check_seeds, task_groups
from lerobot_dexskills.skills import skill

REPORT = "termination_tuning.json"
HOLDOUT_EVERY = 5  # every 5th rollout is held out to score the heads before and after
# The heads predict this quantile of the time left, not its mean: a skill left a frame before its
# goal fails (the next one starts from where the goal was not met), one left a frame after it
# mostly does not. Chosen on the held-out rollouts of the closed loop's tuning seeds (ends early:
# MSE 13 %, 0.7: 9 %, 0.8: 9 %, 0.9: 5 %, but 0.9 ends 2 frames or more early as often as 0.8 and
# holds more skills past the episode's end), README "One-shot imitation in simulation".
QUANTILE = 0.8


@dataclass
class Rollouts:
    """The bank's frames in its own executions of primitive tasks."""

    inputs: np.ndarray  # [N, bank_in] the bank's inputs (normalised observations, phase)
    skills: np.ndarray  # [N] the skill executed
    time_left: np.ndarray  # [N] s to the frame whose action met the goal (reached) or to the episode's end, capped
    reached: np.ndarray  # [N] whether the episode met its goal (time_left exact) or ran out (a lower bound)
    episode: np.ndarray  # [N] the rollout each frame belongs to


def bank_rollouts(policy_path: str | Path, tasks: list[str], *, n_episodes: int, start_seed: int, batch_size: int,
                  fps: int, workers: int = 1) -> tuple[Rollouts, dict[str, float]]:
    """The bank on each primitive task in `tasks`, n_episodes from `start_seed` (in `workers`
    processes), and its success per task."""
    with tempfile.TemporaryDirectory() as tmp:
        res = evaluate_in_sim(policy_path, tasks, n_episodes=n_episodes, start_seed=start_seed, output=tmp,
                              batch_size=batch_size, trace_inputs=True, workers=workers)
    parts = []
    for e, (trace, x) in enumerate(zip(res["episodes"], res["inputs"])):
        steps = len(x)
        frames = np.arange(steps)
        left = (steps - 1 - frames if trace["success"] else steps - frames) / fps
        parts.append((x, np.full(steps, skill(trace["skills"][0]["skill"]).index), np.minimum(left, TIME_LEFT_CAP_S),
                      np.full(steps, trace["success"]), np.full(steps, e)))
    inputs, skills, left, reached, episode = (np.concatenate(c) for c in zip(*parts))
    return Rollouts(inputs.astype(np.float32), skills, left.astype(np.float32), reached, episode), res["per_task"]


def head_loss(pred: torch.Tensor, target: torch.Tensor, reached: torch.Tensor, quantile: float = QUANTILE) -> torch.Tensor:
    """The pinball loss of the `quantile` of the time left where the goal was met; where it was
    not, only predicting less than the lower bound costs (as much as it would have there)."""
    short = target - pred  # > 0: the head says less time is left than there was (ends early)
    loss = torch.maximum(quantile * short, (quantile - 1.0) * short)
    return torch.where(reached, loss, quantile * short.clamp(min=0.0)).mean()


def _predict(policy: DexSkillsPolicy, r: Rollouts, rows: np.ndarray) -> torch.Tensor:
    return policy._predicted_time_left(torch.from_numpy(r.inputs[rows]), r.skills[rows])


def first_end(pred: np.ndarray, threshold: float, frames: int) -> int:
    """The first frame at which `pred` has been under `threshold` on `frames` frames in a row
    (where the auto rule's head would end the skill), len(pred) if none."""
    runs = np.convolve(pred < threshold, np.ones(frames, dtype=int), mode="valid")
    hits = np.flatnonzero(runs == frames)
    return int(hits[0]) + frames - 1 if len(hits) else len(pred)


def _scores(policy: DexSkillsPolicy, r: Rollouts, rows: np.ndarray) -> dict[str, float]:
    """Loss on `rows`, and over their reached episodes where the head first ends the skill
    (`first_end`) against the goal's frame: the fraction ending early and the mean absolute
    error (frames)."""
    with torch.no_grad():
        pred = _predict(policy, r, rows).numpy()
        loss = float(head_loss(torch.from_numpy(pred), torch.from_numpy(r.time_left[rows]), torch.from_numpy(r.reached[rows])))
    cfg, errors = policy.config, []
    for e in np.unique(r.episode[rows]):
        mine = r.episode[rows] == e
        if not r.reached[rows][mine][0]:
            continue
        errors.append(first_end(pred[mine], cfg.termination_left_s, cfg.termination_frames) - (mine.sum() - 1))
    errors = np.asarray(errors)
    return {"loss": loss, "episodes": len(errors), "ends_early": float(np.mean(errors < 0)) if len(errors) else float("nan"),
            "mean_abs_error_frames": float(np.mean(np.abs(errors))) if len(errors) else float("nan")}


def fit_heads(policy: DexSkillsPolicy, r: Rollouts, *, steps: int, lr: float, batch_size: int, seed: int = 0) -> dict:
    """Fine-tune `policy.termination` on the rollouts not held out; the scores of both before and after."""
    held = r.episode % HOLDOUT_EVERY == HOLDOUT_EVERY - 1
    train_rows, held_rows = np.flatnonzero(~held), np.flatnonzero(held)
    before = {"train": _scores(policy, r, train_rows), "held_out": _scores(policy, r, held_rows)}
    params = list(policy.termination.parameters())
    optimiser = torch.optim.Adam(params, lr=lr)
    rng = np.random.default_rng(seed)
    target, reached = torch.from_numpy(r.time_left), torch.from_numpy(r.reached)
    policy.termination.train()
    for _ in tqdm(range(steps), desc="termination heads", unit="step"):
        rows = rng.choice(train_rows, size=min(batch_size, len(train_rows)), replace=False)
        loss = head_loss(_predict(policy, r, rows), target[rows], reached[rows])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    policy.termination.eval()
    return {"frames": {"train": len(train_rows), "held_out": len(held_rows)}, "before": before,
            "after": {"train": _scores(policy, r, train_rows), "held_out": _scores(policy, r, held_rows)}}


@dataclass
class TuningResult:
    output: Path
    bank_success: dict[str, float]
    report: dict


def tune_termination(policy_path: str | Path, output: str | Path, *, tasks: list[str], n_episodes: int, start_seed: int,
                     held_out: range | None = None, batch_size: int = 10, steps: int = 1000, lr: float = 1e-3,
                     overwrite: bool = False, workers: int = 1) -> TuningResult:
    """Write at `output` a copy of the checkpoint at `policy_path` whose termination heads are
    refit on the bank's rollouts of the primitive `tasks` on seeds start_seed.. (refused where
    they meet `held_out`, the evaluation's; simulated in `workers` processes); see the module
    docstring. Atomic."""
    from lerobot_dexskills.segmentation import load_policy

    check_seeds(start_seed, n_episodes, held_out)
    if not_primitive := [t for t in tasks if t not in TASKS or not TASKS[t].primitive]:
        raise ValueError(f"tune-termination runs primitive tasks (one skill each, e.g. {next(iter(task_groups()['skills']))}); "
                         f"not {', '.join(not_primitive)}")
    policy_path = Path(policy_path)
    with atomic_output(output, [policy_path], overwrite=overwrite) as root:
        policy, _ = load_policy(policy_path)
        if policy.config.termination_left_s is None:
            raise ValueError(f"{policy_path}: termination_left_s is None (the heads are not consulted); nothing to tune")
        rollouts, success = bank_rollouts(policy_path, tasks, n_episodes=n_episodes, start_seed=start_seed,
                                          batch_size=batch_size, fps=policy.config.fps, workers=workers)
        report = fit_heads(policy, rollouts, steps=steps, lr=lr, batch_size=1024)
        report |= {"policy": str(policy_path), "tasks": tasks, "episodes_per_task": n_episodes,
                   "seeds": [start_seed, start_seed + n_episodes], "held_out_seeds": [held_out.start, held_out.stop] if held_out else None,
                   "steps": steps, "lr": lr, "quantile": QUANTILE, "bank_success": success}
        shutil.copytree(policy_path, root)
        policy.save_pretrained(root)
        (root / REPORT).write_text(json.dumps(report, indent=2))
    return TuningResult(Path(output), success, report)

