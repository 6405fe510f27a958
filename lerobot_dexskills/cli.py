"""The `dexskills` command: `convert`, `push`, `pull` (and the policy's commands)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from conversions.release import default_release_dir



def _convert(args: argparse.Namespace) -> int:
    from conversions.convert import LONG_HORIZON, PRIMITIVES, convert
    from lerobot_dexskills.hub import push_dataset

    prefix = args.push_to_hub or "local/dexskills"
    result = convert(Path(args.raw_dir), Path(args.output), repo_prefix=prefix, overwrite=args.overwrite)
    print(result.summary())
    if args.push_to_hub:
        for name in (PRIMITIVES, LONG_HORIZON):
            print("pushed", push_dataset(result.output / name, f"{prefix}_{name}"))
    return 0


def _push(args: argparse.Namespace) -> int:
    from lerobot_dexskills.hub import push_dataset

    print("pushed", push_dataset(Path(args.root), args.repo_id, private=args.private))
    return 0


def _push_policy(args: argparse.Namespace) -> int:
    from lerobot_dexskills.hub import push_policy

    print("pushed", push_policy(Path(args.path), args.repo_id, private=args.private))
    return 0


def _pull(args: argparse.Namespace) -> int:
    from lerobot_dexskills.hub import pull_dataset

    ds = pull_dataset(args.repo_id, Path(args.root))
    print(f"pulled {args.repo_id} into {ds.root}: {ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames")
    return 0


def _episode_keys(text: str | None) -> list[str] | None:
    """`--episodes "LH_9, LH_18"` -> ["LH_9", "LH_18"] (spaces stripped, empty items refused)."""
    if text is None:
        return None
    keys = [k.strip() for k in text.split(",")]
    if not all(keys):
        raise ValueError(f"--episodes {text!r}: expected comma-separated episode keys such as LH_5,LH_7")
    return keys


def _record(args: argparse.Namespace) -> int:
    from lerobot_dexskills.recording import RecordingInterrupted, parse_seed_range, record, resolve_tasks, write_summary

    if args.device_args:
        return _record_teleop(args)
    if args.tasks is None or args.seed is None:
        raise ValueError("record needs --tasks and --seed (scripted experts), or --teleop.type=... (a teleoperator)")
    tasks = resolve_tasks(args.tasks)
    held_out = parse_seed_range(args.held_out_seeds) if args.held_out_seeds else None
    try:
        result = record(tasks, args.episodes, args.seed, Path(args.output), overwrite=args.overwrite, held_out=held_out,
                        action_noise=args.action_noise, workers=args.workers)
    except RecordingInterrupted as exc:
        if args.summary and exc.result is not None:
            write_summary(args.summary, exc.result)
        print(f"dexskills record: {exc}", file=sys.stderr)
        return 130
    if args.summary:
        write_summary(args.summary, result)
    for task, c in result.counts.items():
        print(f"  {task:<18} {c['successes']:3d} / {c['attempts']} attempts succeeded")
    print(f"recorded {sum(c['successes'] for c in result.counts.values())} demonstrations, {result.frames} frames "
          f"in {result.seconds:.1f} s -> {result.output}")
    return 0


def _record_teleop(args: argparse.Namespace) -> int:
    """`dexskills record --teleop.type=T [--teleop.*] [--robot.*]`: LeRobot's device configs, parsed by draccus."""
    import draccus
    from lerobot.robots import make_robot_from_config
    from lerobot.teleoperators import make_teleoperator_from_config

    from lerobot_dexskills.recording import RecordingInterrupted, write_summary
    from lerobot_dexskills.teleop_recording import TeleopDevices, config_paths, record_teleop

    if args.tasks is not None or args.seed is not None:
        raise ValueError("--teleop.* records from a teleoperator: give --single-task (and --skill), not --tasks / --seed")
    if args.single_task is None or args.episode_time_s is None:
        raise ValueError("recording from a teleoperator needs --single-task TEXT and --episode-time-s S")
    devices = draccus.parse(TeleopDevices, args=args.device_args)
    robot, teleop = make_robot_from_config(devices.robot), make_teleoperator_from_config(devices.teleop)
    try:
        result = record_teleop(robot, teleop, Path(args.output), episodes=args.episodes, episode_time_s=args.episode_time_s,
                               task=args.single_task, skill=args.skill, overwrite=args.overwrite,
                               inputs=config_paths(devices.teleop) + config_paths(devices.robot))  # fmt: skip
    except RecordingInterrupted as exc:
        if args.summary and exc.result is not None:
            write_summary(args.summary, exc.result)
        print(f"dexskills record: {exc}", file=sys.stderr)
        return 130 if isinstance(exc.__cause__, KeyboardInterrupt) else 1
    if args.summary:
        write_summary(args.summary, result)
    episodes = sum(c["successes"] for c in result.counts.values())
    print(f"recorded {episodes} episodes, {result.frames} frames in {result.seconds:.1f} s -> {result.output}")
    return 0


def _rollout(args: argparse.Namespace) -> int:
    """`dexskills rollout --policy P [--robot.*]`: the policy acting on the robot (`rollout.py`)."""
    import dataclasses
    import json

    import draccus
    from lerobot.robots import make_robot_from_config

    from lerobot_dexskills.rollout import RolloutDevices, rollout

    if any(a.startswith("--teleop.") for a in args.device_args):
        raise ValueError("rollout takes --robot.* (the policy acts, no teleoperator)")
    robot = make_robot_from_config(draccus.parse(RolloutDevices, args=args.device_args).robot)
    steps = round(args.duration_s * robot.config.fps)
    trace = rollout(robot, args.policy, steps=steps, plan=args.plan, sim_task=args.sim_task, seed=args.seed)
    runs = []  # (skill, steps) in order
    for step in trace:
        if runs and runs[-1][0] == step.skill:
            runs[-1][1] += 1
        else:
            runs.append([step.skill, 1])
    print("skills executed: " + ", ".join(f"{name} ({n} steps)" for name, n in runs))
    if trace and trace[-1].skills_done is not None:
        print(f"{args.sim_task}: {trace[-1].skills_done} skill goal(s) met")
    if args.output:
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(json.dumps([dataclasses.asdict(s) for s in trace]))
        tmp.replace(out)
    return 0


def _segment(args: argparse.Namespace) -> int:
    from lerobot_dexskills.atomic_output import check_overlap
    from lerobot_dexskills.segmentation import dataset_fps, segment_dataset, write_segmentation

    check_overlap(args.output, [args.policy, args.dataset])
    preds = segment_dataset(args.policy, args.dataset, _episode_keys(args.episodes), args.decoder)
    path = write_segmentation(preds, args.output, fps=dataset_fps(args.dataset))
    print(f"segmented {len(preds)} episode(s), {sum(len(p.skill_true) for p in preds)} frames -> {path}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from lerobot_dexskills.atomic_output import check_overlap
    from lerobot_dexskills.segmentation import evaluate, segment_dataset

    check_overlap(args.output, [args.policy, args.dataset])
    metrics = evaluate(segment_dataset(args.policy, args.dataset, _episode_keys(args.episodes), args.decoder), args.output)
    pooled = metrics["pooled"]
    print("pooled: " + ", ".join(f"{k} {v:.3f}" for k, v in pooled.items()))
    print(f"-> {Path(args.output) / 'metrics.json'}")
    return 0


def _annotate(args: argparse.Namespace) -> int:
    from lerobot_dexskills.annotation import annotate_dataset

    result = annotate_dataset(args.policy, args.dataset, args.output, overwrite=args.overwrite)
    print(f"annotated {result.episodes} episode(s), {result.frames} frames -> {result.output} "
          f"(predicted segments in meta/episodes as {result.subtask_prefix or ''}subtask_*)")
    return 0


def _choose_decoder(args: argparse.Namespace) -> int:
    from lerobot_dexskills.decoder_choice import REPORT, choose_decoder

    result = choose_decoder(args.policy, args.dataset, args.output, episodes=_episode_keys(args.episodes), overwrite=args.overwrite)
    paper, best = result.table[0], next(row for row in result.table if row["candidate"] == result.chosen)
    for name, row in (("paper's smoothing", paper), ("chosen", best)):
        print(f"{name}: accuracy {row['accuracy']:.3f}, mean IoU {row['mean_iou']:.3f}, edit {row['edit']:.1f}, "
              f"F1@50 {row['f1@50']:.3f}  {row['candidate']}")
    print(f"-> {result.output} (every candidate: {REPORT})")
    return 0


def _tune_termination(args: argparse.Namespace) -> int:
    from lerobot_dexskills.recording import parse_seed_range, resolve_tasks
    from lerobot_dexskills.termination_tuning import tune_termination

    result = tune_termination(args.policy, args.output, tasks=resolve_tasks(args.tasks), n_episodes=args.episodes,
                              start_seed=args.seed, held_out=parse_seed_range(args.held_out_seeds) if args.held_out_seeds else None,
                              batch_size=args.batch_size, steps=args.steps, overwrite=args.overwrite, workers=args.workers)
    before, after = result.report["before"]["held_out"], result.report["after"]["held_out"]
    print(f"bank success over {len(result.bank_success)} primitive tasks: {sum(result.bank_success.values()) / len(result.bank_success):.2f}")
    for name, s in (("before", before), ("after", after)):
        print(f"held-out rollouts {name}: loss {s['loss']:.4f}, the head ends {s['ends_early']:.0%} of {s['episodes']} "
              f"skills early, |end - goal| {s['mean_abs_error_frames']:.1f} frames")
    print(f"-> {result.output}")
    return 0


def _ur_recover(args: argparse.Namespace) -> int:
    from lerobot_dexskills.robots.ur5_allegro.hardware.arm_rtde import ur_rtde_factories
    from lerobot_dexskills.robots.ur5_allegro.hardware.recover import recover

    factories = ur_rtde_factories()
    for step in recover(args.host, factories["dashboard"], lambda host: factories["control"](host, -1.0),
                        hold_s=args.hold_s):  # fmt: skip
        print(step)
    print(f"{args.host}: recovered; reconnect the robot")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dexskills", description="DexSkills for LeRobot: datasets, training helpers, segmentation.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("convert", help="convert the DexSkills release into two LeRobot v3.0 datasets",
                       description="Read a release folder (dataset/, LH_dataset/, json_file/LH_final.json) and write "
                       "OUTPUT/primitives (one episode per demonstration) and OUTPUT/long_horizon (one episode per "
                       "recording), atomically.")
    p.add_argument("--raw-dir", default=str(default_release_dir()), help=f"release folder (default: $DEXSKILLS_DATA or ../shared/dexskills; now {default_release_dir()})")
    p.add_argument("--output", required=True, help="output folder; receives primitives/ and long_horizon/")
    p.add_argument("--push-to-hub", metavar="ORG/NAME", help="also push as ORG/NAME_primitives and ORG/NAME_long_horizon (repo ids local/dexskills_* otherwise)")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it exists (only once the new conversion is complete)")
    p.set_defaults(func=_convert)

    p = sub.add_parser("record", help="record scripted demonstrations in the simulator as one LeRobot dataset",
                       description="Run each task's scripted expert on dexskills_sim, attempt k from reset(seed=S+k); "
                       "successful attempts become episodes of OUTPUT (one LeRobot v3.0 dataset), failed ones are only "
                       "counted. Interrupted, OUTPUT holds the demonstrations completed so far (nothing if none).")
    p.add_argument("--tasks", help="comma list of dexskills_sim task names, or skills / long_horizon / all")
    p.add_argument("--episodes", type=int, required=True, help="attempts per task (N); with --teleop.*: episodes")
    p.add_argument("--seed", type=int, help="seed of attempt 0 (S); attempt k uses S+k")
    p.add_argument("--output", required=True, help="the dataset root to write")
    p.add_argument("--summary", help='also write {"tasks": {name: {"attempts", "successes"}}} to this JSON file')
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it exists (once the new one is complete)")
    p.add_argument("--held-out-seeds", metavar="A:B", help="seeds A <= s < B reserved for evaluation: refused if S..S+N-1 meets them")
    p.add_argument("--action-noise", type=float, default=0.0, metavar="F",
                   help="perturb the experts' flange motion (std F x its per-step caps, the start's experts included) "
                        "and label each frame with the expert's own action: demonstrations of recovering (DART)")
    p.add_argument("--workers", type=int, default=1, metavar="K",
                   help="simulate the attempts in K processes (one per core; the dataset does not depend on K)")
    p.add_argument("--single-task", metavar="TEXT", help="with --teleop.*: the task description of every frame")
    p.add_argument("--skill", help="with --teleop.*: the skill every frame is labelled with (skill.index)")
    p.add_argument("--episode-time-s", type=float, metavar="S", help="with --teleop.*: length of each episode")
    p.epilog = ("From a teleoperator instead of the experts: --teleop.type=T [--teleop.FIELD=...] [--robot.FIELD=...] "
                "(LeRobot's device configs; the robot is ur5_allegro, backend=auto), --single-task, --episode-time-s. "
                "Frames are paced in real time; the action recorded is what the robot sent; a teleoperator with "
                "feedback_features gets those robot observations every step (send_feedback).")
    p.set_defaults(func=_record)

    p = sub.add_parser("rollout", help="run a trained dexskills policy on the ur5_allegro robot (sim or rig)",
                       description="The policy acts on the robot in plan mode with automatic transitions: the robot's "
                       "observation in the release layout (plus the object pose from --sim-task's scene on the sim "
                       "backend), LeRobot's pre/post-processors, the robot's safety limits. --robot.FIELD=... are "
                       "LeRobot's robot config (ur5_allegro, backend=auto). lerobot-rollout cannot drive this robot: "
                       "it passes only .pos/.vel features.")
    p.add_argument("--policy", required=True, help="a saved dexskills policy (…/pretrained_model) with the robot's 18-d action")
    p.add_argument("--duration-s", type=float, required=True, help="how long the policy acts (s, at the robot's fps)")
    p.add_argument("--plan", help="comma-separated skills to execute; default: --sim-task's skills")
    p.add_argument("--sim-task", help="sim backend: the dexskills_sim task whose scene the robot acts in (object pose, goals)")
    p.add_argument("--seed", type=int, default=0, help="with --sim-task: the scene's reset seed")
    p.add_argument("--output", help="write each step's skill, sent action and skill goals met as JSON here")
    p.set_defaults(func=_rollout)

    p = sub.add_parser("push", help="push a converted dataset to the Hugging Face Hub")
    p.add_argument("--root", required=True, help="a converted dataset folder, e.g. OUT/primitives")
    p.add_argument("--repo-id", required=True, help="ORG/NAME on the Hub")
    p.add_argument("--private", action="store_true", default=None, help="create the Hub repository as private")
    p.set_defaults(func=_push)

    p = sub.add_parser("push-policy", help="push a trained dexskills policy to the Hugging Face Hub")
    p.add_argument("--path", required=True, help="a saved policy, e.g. OUT/checkpoints/last/pretrained_model")
    p.add_argument("--repo-id", required=True, help="ORG/NAME on the Hub")
    p.add_argument("--private", action="store_true", default=None, help="create the Hub repository as private")
    p.set_defaults(func=_push_policy)

    p = sub.add_parser("pull", help="download a dataset from the Hugging Face Hub")
    p.add_argument("--repo-id", required=True, help="ORG/NAME on the Hub")
    p.add_argument("--root", required=True, help="local folder to download into")
    p.set_defaults(func=_pull)

    p = sub.add_parser("train", help="lerobot-train with the dataset held in memory (same flags, same outputs)",
                       description="Runs LeRobot's training loop (all lerobot-train flags, e.g. --policy.type=dexskills "
                       "--dataset.repo_id=... --dataset.root=...) with the training dataset served from memory.")

    for name, func, text in (
        ("segment", _segment, "segment recordings: predictions.parquet, timelines, confusion matrix, t-SNE"),
        ("evaluate", _evaluate, "score segmentation against ground truth: metrics.json (the authors' protocol)"),
    ):
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("--policy", required=True, help="a saved dexskills policy, e.g. OUT/checkpoints/last/pretrained_model")
        p.add_argument("--dataset", required=True, help="a LeRobot dataset folder, e.g. CONVERTED/long_horizon")
        p.add_argument("--episodes", help="comma-separated episode keys (LH_5,LH_7); default: all")
        p.add_argument("--output", required=True, help="output folder (its other files are kept; never inside the dataset or policy)")
        p.add_argument("--decoder", choices=("paper", "semi_markov"),
                       help="offline decoder (default: the checkpoint's offline_decoder): the paper's smoothing or semi-Markov")
        p.set_defaults(func=func)
    p = sub.add_parser("annotate", help="copy a LeRobot dataset with per-frame predicted skills and segments",
                       description="Write a copy of any LeRobot dataset with the segmenter's inputs (observation.state and "
                       "observation.haptic_features), adding per-frame "
                       "skill.predicted_index and skill.confidence, the predicted segments as SARM-style subtask columns "
                       "(predicted_subtask_* where the dataset has ground-truth ones) and a timeline per episode; atomically, "
                       "never touching the input.")
    p.add_argument("--policy", required=True, help="a saved dexskills policy, e.g. OUT/checkpoints/last/pretrained_model")
    p.add_argument("--dataset", required=True, help="a local LeRobot dataset folder")
    p.add_argument("--output", required=True, help="the annotated copy's folder (must not exist, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it is a previous output")
    p.set_defaults(func=_annotate)

    p = sub.add_parser("choose-decoder", help="choose a policy's offline decoder on labelled development recordings",
                       description="Decode the dataset's labelled episodes with every offline decoder candidate (the paper's "
                       "smoothing, a grid of semi-Markov settings, each at a lag of 0-2 frames) and write at OUTPUT a copy of the checkpoint whose "
                       "offline decoder is the one with the highest mean of accuracy and mean IoU (every candidate's scores: "
                       "OUTPUT/decoder_choice.json). Choose on recordings you will not report results on.")
    p.add_argument("--policy", required=True, help="a saved dexskills policy")
    p.add_argument("--dataset", required=True, help="a LeRobot dataset with ground-truth skill.index (development recordings)")
    p.add_argument("--episodes", help="comma-separated episode keys; default: all")
    p.add_argument("--output", required=True, help="the new checkpoint's folder (must not exist, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it is a previous output")
    p.set_defaults(func=_choose_decoder)

    p = sub.add_parser("tune-termination", help="refit a policy's termination heads on its own skill executions in the simulator",
                       description="Run the policy's skill bank on primitive dexskills_sim tasks (attempt k on reset(seed=S+k)), "
                       "keep its inputs and when each goal was met, and write at OUTPUT a copy of the checkpoint whose "
                       "termination heads are fine-tuned on them (report: OUTPUT/termination_tuning.json).")
    p.add_argument("--policy", required=True, help="a saved dexskills policy trained on dexskills_sim primitives")
    p.add_argument("--output", required=True, help="the tuned checkpoint's folder (must not exist, or --overwrite)")
    p.add_argument("--tasks", default="skills", help="primitive tasks to run (default: skills, every one)")
    p.add_argument("--episodes", type=int, default=10, help="attempts per task (N, default 10)")
    p.add_argument("--seed", type=int, required=True, help="seed of attempt 0 (S); keep them apart from evaluation seeds")
    p.add_argument("--held-out-seeds", metavar="A:B", help="seeds A <= s < B reserved for evaluation: refused if S..S+N-1 meets them")
    p.add_argument("--batch-size", type=int, default=10, help="envs run together (LeRobot's vectorised envs)")
    p.add_argument("--steps", type=int, default=1000, help="optimiser steps of the fine-tuning")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it is a previous output")
    p.add_argument("--workers", type=int, default=1, metavar="K", help="run the tasks in K processes (one per core)")
    p.set_defaults(func=_tune_termination)

    p = sub.add_parser("ur-recover", help="bring the UR5 out of a protective stop (explicit, never automatic)",
                       description="Over the Dashboard server: refuse an emergency stop (release the button first), "
                       "close the safety popup, unlock the protective stop once it is --hold-s old, then re-upload "
                       "the RTDE control script. Clear the cause of the stop first.")
    p.add_argument("--host", required=True, help="the UR controller's IP address (the robot's ur5_host)")
    p.add_argument("--hold-s", type=float, default=5.0, help="wait before unlocking (the controller refuses under 5 s)")
    p.set_defaults(func=_ur_recover)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["train"] and not {"-h", "--help"} & set(argv[1:2]):
        from lerobot_dexskills.training import main as train_main

        train_main(argv[1:])  # lerobot-train's own parser reads the flags
        return 0
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    device_args = [a for a in rest if a.startswith(("--teleop.", "--robot."))]
    if args.command not in ("record", "rollout") and device_args or len(device_args) != len(rest):
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    if any(a.startswith("--robot.") for a in device_args) and not any(a.startswith("--robot.type") for a in device_args):
        device_args.insert(0, "--robot.type=ur5_allegro")  # draccus needs the choice to take its fields
    args.device_args = device_args
    try:
        return args.func(args)
    except (ValueError, OSError, RuntimeError) as exc:  # OSError: FileExistsError, PermissionError, ...
        print(f"dexskills {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
