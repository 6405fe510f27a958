"""One-shot imitation in simulation, end to end: record -> train -> segment -> execute.

    python examples/closed_loop.py --output DIR [--quick] [--eval-seed-start S] [--episodes N] [--videos K] [--workers K]

1. `dexskills record --tasks skills --action-noise 0.05`: scripted demonstrations of every
   primitive skill the simulator has, on every object and from every start a long-horizon task
   gives it (the task's own prefix run at reset; seeds 0..N-1 each), one LeRobot dataset:
   DIR/sim/primitives. The experts act perturbed and the frames keep their own actions (DART):
   the bank sees how to recover from the drift its own skills leave, at each start and within
   the skill.
2. `dexskills train` (LeRobot's training loop) on it: the segmenter as for the release without the
   session-shift augmentation and with class-balanced labels (`SIM_SEGMENTER`), the skill
   bank acting with the robot's 18-d action: DIR/train/checkpoints/last/pretrained_model. Then
   `dexskills tune-termination`: the bank runs every primitive task (seeds from TUNE_SEED) and the
   termination heads are refit on its own executions, where its goals come later than the
   expert's: DIR/tuned_termination (its report: held-out rollouts before and after, in
   results.json under "termination_tuning").
3. `dexskills choose-decoder` picks the offline decoder (the paper's smoothing or one of a grid
   of semi-Markov settings, `decoder_choice`) on development demonstrations of the long-horizon
   tasks (seeds from DEV_SEED, never evaluated on): DIR/tuned, the checkpoint every later step
   uses (every candidate's scores: DIR/tuned/decoder_choice.json). Then one demonstration of each
   long-horizon task (seeds from DEMO_SEED, never used for training or choosing; the first of
   DEMO_ATTEMPTS seeds the expert succeeds on) is segmented with it by `dexskills segment`: a
   plan per task (DIR/plans.json; predicted runs shorter than half their skill's shortest
   demonstration are no plan steps, `segmentation.plan_from_labels`), scored against the
   demonstration's ground truth (DIR/segmentation). A task whose expert failed every attempt has
   no plan: (c) scores 0 there and results.json lists it under "undemonstrated".
4. Execution in LeRobot's evaluation loop (`eval_policy_all`, rendering off) on seeds from S,
   disjoint from every recording seed: (a) oracle plan + oracle transitions, (b) oracle plan +
   automatic transitions, (c) segmented plan + automatic transitions, (d) each skill alone from
   each of its starts (a primitive task), beside the scripted expert on the same seeds; a skill's
   rate is the mean over its starts, each start's is in results.json under "per_primitive_task".
   LeRobot's eval_info.json and a per-skill skills.json
   per run under DIR/eval/<method>.

Writes DIR/results.json, DIR/table.md and DIR/success.png; with `--videos K`, a separate rendered
run of (c), K episodes per long-horizon task from seed S: LeRobot's videos under DIR/videos/videos. Long-horizon methods are reported for
the long-horizon tasks the simulator has; with none, only (d) runs and the table says so.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_dexskills.cli import main as dexskills
from lerobot_dexskills.decoder_choice import REPORT as DECODER_REPORT
from lerobot_dexskills.envs.tasks import make_task
from lerobot_dexskills.evaluation.sim_eval import evaluate_in_sim
from lerobot_dexskills.recording import attempts, record, resolve_tasks, task_groups
from lerobot_dexskills.segmentation import load_policy, plan_from_labels, plan_min_frames
from lerobot_dexskills.skills import SKILLS
from lerobot_dexskills.termination_tuning import REPORT as TUNING_REPORT
from lerobot_dexskills.training import recommended_train_args

TRAIN_SEED = 0  # recording seeds of the primitives: TRAIN_SEED .. TRAIN_SEED + N - 1
TUNE_SEED = 50_000  # the bank's own rollouts of the primitives that refit the termination heads
DEMO_SEED = 100_000  # the one demonstration per long-horizon task: the first success of seeds from here
DEMO_ATTEMPTS = 3
DEV_SEED = 150_000  # development demonstrations that choose the offline decoder
EVAL_SEED = 200_000  # evaluation seeds start here by default
ACTION_NOISE = 0.05  # the primitives' DART noise: at 0.1 the expert's pre_grasp after the flip fell to 2/5
# The segmenter as for the release, less what simulates the release's recording sessions: the
# simulator's sensors read alike in every episode, so no per-window offset and gain, and its
# rare skills (a 3-frame touch, a 6-frame pre_rotate) weigh as (share of frames) ** -0.5 in the label
# loss. Chosen on the development demonstrations (seeds from DEV_SEED; README, "One-shot imitation").
SIM_SEGMENTER = ("--policy.offset_noise_std=0", "--policy.scale_noise_std=0", "--policy.class_balance=0.5")
METHODS = {  # name -> (plans, transition)
    "oracle_plan_oracle_transitions": ("oracle", "oracle"),
    "oracle_plan_auto": ("oracle", "auto"),
    "segmented_plan_auto": ("segmented", "auto"),
}


def step(*argv: str) -> None:
    if rc := dexskills(list(argv)):
        raise SystemExit(rc)


def expert_success(tasks: list[str], seeds: range, workers: int) -> dict[str, float]:
    """The scripted expert's success per task on `seeds` (fresh resets, same as the policy's)."""
    successes: dict[str, list[bool]] = {task: [] for task in tasks}
    for task, _, frames in attempts(tasks, seeds, workers=workers):
        successes[task].append(frames is not None)
    return {task: float(np.mean(s)) for task, s in successes.items()}


def per_skill(rates: dict[str, float]) -> dict[str, float]:
    """Primitive-task rates -> each skill's mean over its starts (the tasks whose description it is)."""
    by_skill: dict[str, list[float]] = {}
    for task, rate in rates.items():
        by_skill.setdefault(make_task(task).description, []).append(rate)
    return {s: float(np.mean(r)) for s, r in by_skill.items()}


def first_demonstrations(dataset: Path) -> dict[str, int]:
    """Each task description's first recorded episode (its one demonstration)."""
    episodes = pd.concat([pd.read_parquet(p) for p in sorted((dataset / "meta" / "episodes").glob("*/*.parquet"))])
    first: dict[str, int] = {}
    for e, tasks in sorted(zip(episodes["episode_index"], episodes["tasks"])):
        first.setdefault(list(tasks)[0], int(e))
    return first


def segmented_plans(predictions: Path, dataset: Path, min_frames: np.ndarray) -> dict[str, list[str]]:
    """Each demonstration's plan (`plan_from_labels` of its predicted skills), keyed by its task
    description (the episode's `task` in the dataset), as `--policy.plans` reads them."""
    preds = pd.read_parquet(predictions)
    episodes = pd.concat([pd.read_parquet(p) for p in sorted((dataset / "meta" / "episodes").glob("*/*.parquet"))])
    task_of = {int(e): list(t)[0] for e, t in zip(episodes["episode_index"], episodes["tasks"])}
    return {task_of[int(ep)]: [SKILLS[i].name for i in plan_from_labels(group["skill_pred"].to_numpy(), min_frames)]
            for ep, group in preds.groupby("episode_index")}


def pooled(metrics: Path) -> dict[str, float]:
    return {k: json.loads(metrics.read_text())["pooled"][k] for k in ("accuracy", "mean_iou", "edit", "f1@50")}


def one_per_task(dataset: Path) -> str:
    """`--episodes` keys of each task's first recorded episode."""
    return ",".join(f"episode_{i}" for i in first_demonstrations(dataset).values())


def decoder_text(candidate: dict) -> str:
    """A `decoder_choice` candidate in words, for the table."""
    lag = f", lag {candidate['decoder_lag_frames']} frame(s)"
    if candidate["offline_decoder"] == "paper":
        return "the paper's smoothing" + lag
    return (f"semi-Markov: duration log-std {candidate['decoder_duration_log_std']}, "
            f"weight {candidate['decoder_duration_weight']:g}, class prior {candidate['decoder_prior_weight']:g}, "
            f"pre bonus {candidate['decoder_pre_bonus']:g}" + lag)


def write_plans(path: Path, plans: dict[str, list[str]]) -> Path:
    """A `--policy.plans` file: {env task description: comma-separated skill plan}."""
    path.write_text(json.dumps({k: ",".join(v) for k, v in plans.items()}, indent=2))
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", required=True, help="where everything is written")
    parser.add_argument("--quick", action="store_true", help="few demonstrations, epochs and evaluation episodes (minutes)")
    parser.add_argument("--eval-seed-start", type=int, default=EVAL_SEED, help="first evaluation seed")
    parser.add_argument("--episodes", type=int, help="demonstrations per primitive task (default 20, quick 10)")
    parser.add_argument("--eval-episodes", type=int, help="evaluation episodes per task and method (default 20, quick 3)")
    parser.add_argument("--epochs", type=int, help="training passes over the primitives (default 30, quick 8)")
    parser.add_argument("--videos", type=int, default=0, help="then a separate rendered run of (c): this many episodes "
                        "per long-horizon task, LeRobot's videos under DIR/videos (rendering costs ~70 ms a frame)")
    parser.add_argument("--action-noise", type=float, default=ACTION_NOISE, help="the primitives' action noise "
                        "(`dexskills record --action-noise`; 0: the experts' own motion)")
    parser.add_argument("--batch-size", type=int, help="evaluation envs run together (LeRobot's vectorised envs; "
                        "default: all of a task's evaluation episodes at once)")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="processes that simulate recordings, "
                        "tuning and evaluations (default: one per core; results do not depend on it)")
    args = parser.parse_args()
    out = Path(args.output)
    n_demos = args.episodes or (10 if args.quick else 20)
    n_eval = args.eval_episodes or (3 if args.quick else 20)
    epochs = args.epochs or (8 if args.quick else 30)
    n_tune = 3 if args.quick else 10
    eval_seeds = range(args.eval_seed_start, args.eval_seed_start + n_eval)
    batch = args.batch_size or n_eval
    held_out = range(min(DEMO_SEED, eval_seeds.start), max(DEMO_SEED + 1, eval_seeds.stop))
    for name, used in (("recording", range(TRAIN_SEED, TRAIN_SEED + n_demos)), ("tuning", range(TUNE_SEED, TUNE_SEED + n_tune))):
        if max(used.start, eval_seeds.start) < min(used.stop, eval_seeds.stop):
            raise SystemExit(f"--eval-seed-start {eval_seeds.start}: evaluation seeds overlap the {name} seeds {used.start}..{used.stop - 1}")
    skills, long_horizon = task_groups()["skills"], task_groups()["long_horizon"]
    timings = {}

    t = time.perf_counter()
    primitives = out / "sim" / "primitives"
    result = record(resolve_tasks("skills"), n_demos, TRAIN_SEED, primitives, overwrite=True, held_out=held_out,
                    action_noise=args.action_noise, workers=args.workers)
    timings["record"] = time.perf_counter() - t
    t = time.perf_counter()
    train_dir = out / "train"
    shutil.rmtree(train_dir, ignore_errors=True)
    step("train", *recommended_train_args(primitives, train_dir, num_frames=result.frames, epochs=epochs,
                                          extra=("--dataset.repo_id=local/dexskills_sim", *SIM_SEGMENTER)))
    timings["train"] = time.perf_counter() - t
    t = time.perf_counter()
    ckpt = out / "tuned_termination"  # then DIR/tuned, with the offline decoder chosen, where there are long-horizon tasks
    step("tune-termination", "--policy", str(train_dir / "checkpoints" / "last" / "pretrained_model"), "--output", str(ckpt),
         "--episodes", str(n_tune), "--seed", str(TUNE_SEED), "--held-out-seeds", f"{held_out.start}:{held_out.stop}",
         "--batch-size", str(n_tune), "--workers", str(args.workers), "--overwrite")
    timings["tune termination"] = time.perf_counter() - t

    results: dict = {"methods": {}, "per_skill": {}, "segmentation": None, "seeds": {
        "train": [TRAIN_SEED, TRAIN_SEED + n_demos], "termination_tuning": [TUNE_SEED, TUNE_SEED + n_tune],
        "demonstration": DEMO_SEED, "eval": [eval_seeds.start, eval_seeds.stop]},
        "primitives": {"action_noise": args.action_noise, "recorded": result.counts},
        "termination_tuning": json.loads((ckpt / TUNING_REPORT).read_text())}
    if long_horizon:
        t = time.perf_counter()
        dev, demos = out / "sim" / "development", out / "sim" / "demonstrations"
        record(long_horizon, DEMO_ATTEMPTS, DEV_SEED, dev, overwrite=True, held_out=eval_seeds, workers=args.workers)
        step("choose-decoder", "--policy", str(ckpt), "--dataset", str(dev), "--output", str(out / "tuned"), "--overwrite")
        ckpt = out / "tuned"
        choice = json.loads((ckpt / DECODER_REPORT).read_text())
        scored = {decoder_text(row["candidate"]): {k: row[k] for k in ("accuracy", "mean_iou", "edit", "f1@50")}
                  for row in choice["candidates"] if row["candidate"] in (choice["chosen"], choice["candidates"][0]["candidate"])}
        results["decoder"] = {"chosen": decoder_text(choice["chosen"]), "config": choice["chosen"], "development": scored,
                              "candidates": len(choice["candidates"]), "development_episodes": len(choice["episodes"]),
                              "development_seeds": DEV_SEED}
        record(long_horizon, DEMO_ATTEMPTS, DEMO_SEED, demos, overwrite=True, held_out=eval_seeds, workers=args.workers)
        first = first_demonstrations(demos)  # task description -> episode index: the one demonstration
        seg = out / "segmentation"
        shutil.rmtree(seg, ignore_errors=True)
        for command in ("segment", "evaluate"):
            step(command, "--policy", str(ckpt), "--dataset", str(demos), "--episodes", one_per_task(demos),
                 "--output", str(seg))
        results["segmentation"] = pooled(seg / "metrics.json")
        segmented = segmented_plans(seg / "predictions.parquet", demos, plan_min_frames(load_policy(ckpt)[0]))
        oracle = {make_task(t_).description: list(make_task(t_).skills) for t_ in long_horizon}
        plan_files = {"oracle": write_plans(out / "oracle_plans.json", oracle), "segmented": write_plans(out / "plans.json", segmented)}
        demonstrated = [t_ for t_ in long_horizon if make_task(t_).description in first]
        results["undemonstrated"] = [t_ for t_ in long_horizon if t_ not in demonstrated]  # every expert attempt failed
        timings["demonstrate + segment"] = time.perf_counter() - t
        for name, (plans, transition) in METHODS.items():
            t = time.perf_counter()
            tasks = long_horizon if plans == "oracle" else demonstrated
            res = evaluate_in_sim(ckpt, tasks, n_episodes=n_eval, start_seed=eval_seeds.start, output=out / "eval" / name,
                                  batch_size=batch, workers=args.workers,
                                  policy_overrides={"mode": "plan", "transition": transition, "plans": str(plan_files[plans])})
            per_task = {t_: res["per_task"].get(t_, 0.0) for t_ in long_horizon}  # no demonstration: no plan, no success
            results["methods"][name] = {"per_task": per_task, "mean": float(np.mean(list(per_task.values())))}
            timings[name] = time.perf_counter() - t
        if args.videos:  # numbers come from the runs above, rendering off; this run is only for watching
            t = time.perf_counter()
            evaluate_in_sim(ckpt, demonstrated, n_episodes=args.videos, start_seed=eval_seeds.start, output=out / "videos",
                            batch_size=1, videos=args.videos,
                            policy_overrides={"mode": "plan", "transition": "auto", "plans": str(plan_files["segmented"])})
            timings["videos"] = time.perf_counter() - t

    t = time.perf_counter()
    bank = evaluate_in_sim(ckpt, skills, n_episodes=n_eval, start_seed=eval_seeds.start, output=out / "eval" / "skills_alone",
                           batch_size=batch, workers=args.workers, policy_overrides={"mode": "plan", "transition": "auto"})
    expert = expert_success(skills, eval_seeds, args.workers)
    results["per_primitive_task"] = {"bank": bank["per_task"], "expert": expert}
    results["per_skill"] = {who: per_skill(rates) for who, rates in results["per_primitive_task"].items()}
    timings["skills alone (bank + expert)"] = time.perf_counter() - t
    results["timings_s"] = timings
    (out / "results.json").write_text(json.dumps(results, indent=2))
    write_report(out, results)
    print((out / "table.md").read_text())


def write_report(out: Path, results: dict) -> None:
    """DIR/table.md and DIR/success.png from results.json's content."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    lines = ["| skill | skill bank | scripted expert |", "|---|---|---|"]
    bank, expert = results["per_skill"]["bank"], results["per_skill"]["expert"]
    lines += [f"| {s} | {bank[s]:.2f} | {expert[s]:.2f} |" for s in bank]
    lines.append(f"| mean | {np.mean(list(bank.values())):.2f} | {np.mean(list(expert.values())):.2f} |")
    if results["methods"]:
        tasks = list(next(iter(results["methods"].values()))["per_task"])
        lines += ["", "| method | " + " | ".join(tasks) + " | mean |", "|---" * (len(tasks) + 2) + "|"]
        lines += [f"| {m} | " + " | ".join(f"{r['per_task'][t]:.2f}" for t in tasks) + f" | {r['mean']:.2f} |"
                  for m, r in results["methods"].items()]
        seg, dec = results["segmentation"], results["decoder"]
        lines += ["", f"Segmentation of the one-shot demonstrations ({dec['chosen']}): accuracy {seg['accuracy']:.3f}, "
                  f"mean IoU {seg['mean_iou']:.3f}, edit {seg['edit']:.1f}, F1@50 {seg['f1@50']:.3f}",
                  f"Development demonstrations ({dec['development_episodes']}, seeds from {dec['development_seeds']}, which chose "
                  f"it of {dec['candidates']} decoders): "
                  + "; ".join(f"{d}: accuracy {m['accuracy']:.3f} / mean IoU {m['mean_iou']:.3f}" for d, m in dec["development"].items())]
    else:
        lines += ["", "No long-horizon task exists in the simulator yet: methods (a)-(c) did not run."]
    (out / "table.md").write_text("\n".join(lines) + "\n")

    fig = Figure(figsize=(max(6, 0.6 * len(bank)), 3.2))
    ax = fig.add_subplot()
    x = np.arange(len(bank))
    ax.bar(x - 0.2, list(bank.values()), 0.4, label="skill bank")
    ax.bar(x + 0.2, [expert[s] for s in bank], 0.4, label="scripted expert")
    ax.set_xticks(x, list(bank), rotation=30, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=110)


if __name__ == "__main__":
    main()
