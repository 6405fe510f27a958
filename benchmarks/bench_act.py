"""Method (e) of the closed loop: LeRobot's own ACT, trained per task on 1 and on 10 demonstrations,
as a baseline beside the DexSkills skill bank in `dexskills_sim`.

    python benchmarks/bench_act.py --output DIR [--quick] [--tasks task_b,task_c] [--steps N] [--eval-episodes N]

DexSkills segments one demonstration into skills it already has; ACT has to learn the whole task
from the demonstrations alone. Per task (default task_a and task_b, the paper's real-robot tasks, and
task_c, task_f, task_k, task_n; the mean is over the tasks run, named in the table):

1. Demonstrations by the scripted expert (`recording.record`), seeds from DEMO_SEED, held out from
   the evaluation seeds: `act_n1` trains on the one demonstration `examples/closed_loop.py` uses
   (the first success of its DEMO_ATTEMPTS seeds), `act_n10` on the first 10 successes of
   `--demo-attempts` seeds (fewer if the expert succeeded less often; results.json counts them).
   Each training set is its own dataset (LeRobot's `delete_episodes`), so the normalisation
   statistics are those of the demonstrations trained on.
2. `dexskills train --policy.type=act` (LeRobot's training loop, the dataset served from memory),
   inputs `observation.state` (27) and `observation.environment_state` (14) only: the haptic
   features are the skill bank's input, not ACT's, and `observation.skills_done` is the env's
   oracle progress signal, which no policy may read.
3. LeRobot's evaluation loop (`evaluation.sim_eval.evaluate_in_sim`) on seeds from
   `--eval-seed-start`, `--eval-episodes` per task.

ACT, CPU-sized (`ACT_SIZE`): dim_model 128, 4 heads, feed-forward 512, 2 encoder layers, 1 decoder
layer, VAE encoder of 2 layers with latent 16, chunk 20 steps (1 s at 20 Hz) of which 10 are
executed before the next inference, learning rate 1e-4 (LeRobot's 1e-5 is tuned for runs 30x
longer); `--steps` (default 3000) at batch `--batch-size` (default 64); otherwise LeRobot's defaults.

A task whose expert fails every attempt has nothing to imitate: no ACT runs there, and it is listed
under "undemonstrated", outside the mean.

Writes results["methods"]["act_n1"] and ["act_n10"] ({"per_task", "mean" over the covered tasks,
"tasks" covered, "demonstrations" per task, "undemonstrated"}) and results["act"] (configuration, seeds, tasks not
covered, timings) into DIR/results.json, beside what `examples/closed_loop.py` wrote there, and
DIR/act_table.md; checkpoints under DIR/act/<task>/<method>, LeRobot's eval_info.json under
DIR/eval/<method>/<task>.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.dataset_tools import delete_episodes
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from tqdm import tqdm

from lerobot_dexskills.envs.tasks import TASKS, make_task
from lerobot_dexskills.evaluation.sim_eval import evaluate_in_sim
from lerobot_dexskills.recording import record

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from closed_loop import DEMO_ATTEMPTS, DEMO_SEED, EVAL_SEED, step  # noqa: E402

DEFAULT_TASKS = ("task_a", "task_b", "task_c", "task_f", "task_k", "task_n")  # A and B, four more
QUICK_TASKS = ("task_b", "task_f")
DEMO_ATTEMPTS_N10 = 14  # expert attempts from DEMO_SEED to find 10 successes
METHODS = {"act_n1": 1, "act_n10": 10}  # method -> demonstrations per task
ACT_SIZE = {"dim_model": 128, "n_heads": 4, "dim_feedforward": 512, "n_encoder_layers": 2, "n_decoder_layers": 1,
            "n_vae_encoder_layers": 2, "latent_dim": 16, "chunk_size": 20, "n_action_steps": 10, "optimizer_lr": 1e-4}
INPUTS = {OBS_STATE: "STATE", OBS_ENV_STATE: "ENV"}  # what ACT sees; never haptics, never skills_done
REPO_ID = "local/dexskills_sim"


def long_horizon(names: list[str]) -> list[str]:
    """`names`, checked to be the simulator's long-horizon tasks (any other name is an error)."""
    unknown = [n for n in names if n not in TASKS or TASKS[n].primitive]
    if unknown or not names:
        raise SystemExit(f"--tasks: {unknown or names} are not long-horizon tasks; expected names from "
                         f"{sorted(t for t in TASKS if not TASKS[t].primitive)}")
    return names


def demonstrations(dataset: Path) -> dict[str, list[int]]:
    """Each task description's recorded episodes in recording (seed) order: the first is the one
    demonstration (`closed_loop.first_demonstrations`)."""
    episodes = LeRobotDatasetMetadata(REPO_ID, root=dataset).episodes
    by_task: dict[str, list[int]] = {}
    for e, tasks in sorted(zip(episodes["episode_index"], episodes["tasks"])):
        by_task.setdefault(list(tasks)[0], []).append(int(e))
    return by_task


def subset(dataset: Path, episodes: list[int], output: Path) -> Path:
    """A dataset of `episodes` only, with their own statistics (LeRobot's `delete_episodes`);
    the dataset itself when it holds nothing else."""
    source = LeRobotDataset(REPO_ID, root=dataset)
    drop = [e for e in range(source.meta.total_episodes) if e not in episodes]
    if not drop:
        return dataset
    shutil.rmtree(output, ignore_errors=True)
    delete_episodes(source, drop, output_dir=output, repo_id=REPO_ID)
    return output


def train_args(dataset: Path, output: Path, *, steps: int, batch_size: int) -> list[str]:
    """`dexskills train` flags: ACT_SIZE, inputs INPUTS only, one checkpoint at the end."""
    meta = LeRobotDatasetMetadata(REPO_ID, root=dataset)
    inputs = {k: {"type": t, "shape": list(meta.features[k]["shape"])} for k, t in INPUTS.items()}
    return ["--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
            f"--policy.input_features={json.dumps(inputs)}", *(f"--policy.{k}={v}" for k, v in ACT_SIZE.items()),
            f"--dataset.repo_id={REPO_ID}", f"--dataset.root={dataset}", f"--output_dir={output}",
            f"--steps={steps}", f"--batch_size={batch_size}", "--num_workers=0", f"--save_freq={steps}",
            f"--log_freq={max(1, steps // 10)}", "--wandb.enable=false"]


def train_act(dataset: Path, output: Path, *, steps: int, batch_size: int) -> Path:
    """Train ACT on `dataset` through LeRobot's loop; the saved policy's path."""
    shutil.rmtree(output, ignore_errors=True)  # lerobot-train refuses an existing output_dir
    step("train", *train_args(dataset, output, steps=steps, batch_size=batch_size))
    return output / "checkpoints" / "last" / "pretrained_model"


def n_parameters(checkpoint: Path) -> int:
    """The saved policy's learnable parameters (what "CPU-sized" means here)."""
    from lerobot.policies.act.modeling_act import ACTPolicy

    return sum(p.numel() for p in ACTPolicy.from_pretrained(checkpoint).parameters() if p.requires_grad)


def method_entry(rates: dict[str, float], counts: dict[str, int]) -> dict:
    """A results.json method. A task the expert never demonstrated has no ACT to run: it is listed
    under "undemonstrated", outside the mean (which is over "tasks", the ones ACT covers)."""
    tasks = [t for t, n in counts.items() if n]
    return {"per_task": {t: rates[t] for t in tasks}, "mean": float(np.mean([rates[t] for t in tasks])) if tasks else 0.0,
            "tasks": tasks, "demonstrations": counts, "undemonstrated": [t for t, n in counts.items() if not n]}


def merge_results(path: Path, methods: dict[str, dict], act: dict) -> dict:
    """Add `methods` (and the "act" record) to results.json, keeping everything else there;
    written whole or not at all (temporary file, then rename)."""
    results = json.loads(path.read_text()) if path.exists() else {}
    results.setdefault("methods", {}).update(methods)
    results["act"] = act
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(results, indent=2))
    os.replace(tmp, path)
    return results


def table(methods: dict[str, dict], act: dict) -> str:
    """Markdown: task x method success (demonstrations trained on), the mean over the covered tasks."""
    names = list(methods)
    cell = lambda m, t: (f"{methods[m]['per_task'][t]:.2f} ({methods[m]['demonstrations'][t]} demos)"  # noqa: E731
                         if t in methods[m]["per_task"] else "- (no demonstration)")
    lines = ["| task | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    lines += [f"| {t} | " + " | ".join(cell(m, t) for m in names) + " |" for t in methods[names[0]]["demonstrations"]]
    lines += ["| mean | " + " | ".join(f"{methods[m]['mean']:.2f} over {', '.join(methods[m]['tasks']) or 'no task'}"
                                       for m in names) + " |"]
    size = ", ".join(f"{k} {v}" for k, v in act["config"].items())
    seeds, undemonstrated = act["seeds"], sorted({t for m in methods.values() for t in m["undemonstrated"]})
    lines += ["", f"ACT: {act['parameters']:,} learnable parameters (VAE encoder included); {size}; inputs "
              f"{', '.join(act['inputs'])}. Evaluation seeds {seeds['eval'][0]}..{seeds['eval'][1] - 1}; "
              f"demonstrations: the first successes of the expert's attempts from seed {seeds['demonstration']} "
              f"({', '.join(f'{m} {n}' for m, n in seeds['attempts'].items())} attempts)."]
    if undemonstrated:
        lines.append(f"No demonstration (the scripted expert failed every attempt): {', '.join(undemonstrated)}.")
    return "\n".join(lines) + "\n"


def run(out: Path, tasks: list[str], *, steps: int, batch_size: int, n_eval: int, eval_start: int,
        attempts: dict[str, int]) -> dict:
    """Record, train and evaluate every (task, method); merge into OUT/results.json; the results.
    `attempts`: expert seeds from DEMO_SEED per method (its demonstrations: the first successes)."""
    eval_seeds = range(eval_start, eval_start + n_eval)
    timings: dict[str, float] = {}
    sources = {m: out / "act" / f"demonstrations_{attempts[m]}" for m in METHODS}  # methods may share one
    for dataset, n in {d: attempts[m] for m, d in sources.items()}.items():
        t = time.perf_counter()
        record(tasks, n, DEMO_SEED, dataset, overwrite=True, held_out=eval_seeds)
        timings[f"record {n} attempts per task"] = time.perf_counter() - t
    rates: dict[str, dict[str, float]] = {m: {} for m in METHODS}
    counts: dict[str, dict[str, int]] = {m: {} for m in METHODS}
    checkpoint = None
    for task, method in tqdm([(t, m) for t in tasks for m in METHODS], desc="ACT (task, method)"):
        episodes = demonstrations(sources[method]).get(make_task(task).description, [])[: METHODS[method]]
        counts[method][task] = len(episodes)
        if not episodes:
            continue  # the expert failed every attempt: nothing to imitate
        t = time.perf_counter()
        run_dir = out / "act" / task / method
        train_set = subset(sources[method], episodes, run_dir / "dataset")
        checkpoint = train_act(train_set, run_dir / "train", steps=steps, batch_size=batch_size)
        timings[f"train {task} {method}"] = time.perf_counter() - t
        t = time.perf_counter()
        res = evaluate_in_sim(checkpoint, [task], n_episodes=n_eval, start_seed=eval_start,
                              output=out / "eval" / method / task, batch_size=n_eval)
        rates[method][task] = res["per_task"][task]
        timings[f"eval {task} {method}"] = time.perf_counter() - t
    methods = {m: method_entry(rates[m], counts[m]) for m in METHODS}
    act = {"config": {**ACT_SIZE, "steps": steps, "batch_size": batch_size}, "inputs": list(INPUTS),
           "parameters": n_parameters(checkpoint) if checkpoint else 0,
           "seeds": {"demonstration": DEMO_SEED, "attempts": attempts, "eval": [eval_seeds.start, eval_seeds.stop]},
           "timings_s": timings}
    merge_results(out / "results.json", methods, act)
    (out / "act_table.md").write_text(table(methods, act))
    return {"methods": methods, "act": act}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", required=True, help="the closed loop's output folder (results.json is merged)")
    parser.add_argument("--quick", action="store_true", help=f"smoke run: {','.join(QUICK_TASKS)}, 50 steps, 2 episodes")
    parser.add_argument("--tasks", help=f"comma-separated long-horizon tasks (default {','.join(DEFAULT_TASKS)})")
    parser.add_argument("--steps", type=int, help="training steps per (task, method) (default 3000, quick 50)")
    parser.add_argument("--batch-size", type=int, default=64, help="training batch size")
    parser.add_argument("--eval-episodes", type=int, help="evaluation episodes per task and method (default 10, quick 2)")
    parser.add_argument("--eval-seed-start", type=int, default=EVAL_SEED, help="first evaluation seed")
    parser.add_argument("--demo-attempts", type=int, default=DEMO_ATTEMPTS_N10,
                        help="expert attempts from DEMO_SEED whose first 10 successes act_n10 trains on")
    args = parser.parse_args()
    names = args.tasks.split(",") if args.tasks else list(QUICK_TASKS if args.quick else DEFAULT_TASKS)
    tasks = long_horizon([n.strip() for n in names if n.strip()])
    print(f"ACT on {', '.join(tasks)}")
    start = time.perf_counter()
    result = run(Path(args.output), tasks, steps=args.steps or (50 if args.quick else 3000), batch_size=args.batch_size,
                 n_eval=args.eval_episodes or (2 if args.quick else 10), eval_start=args.eval_seed_start,
                 attempts={"act_n1": DEMO_ATTEMPTS, "act_n10": args.demo_attempts})
    print((Path(args.output) / "act_table.md").read_text())
    for name, seconds in result["act"]["timings_s"].items():
        print(f"{name}: {seconds:.1f} s")
    print(f"total: {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
