"""`dexskills record --teleop.type=...`: demonstrations from a teleoperator, on either backend.

LeRobot's `record_loop` records the teleoperator's command before the robot's safety limits,
resets nothing between episodes and sends haptic feedback only to one robot's teleoperator.
This loop records, per frame at the robot's 20 fps (paced in real time: a person or a device
is on the other end):

- `observation.state` (27) and `observation.haptic_features` (83): the release's layout, from
  the robot's observation through `features.HapticFeatureExtractor` (the one the simulator
  and `ReleaseObservationProcessorStep` use), restarted every episode;
- `action` (18): what the robot sent, after its safety limits (`UR5Allegro.send_action`);
- `skill.index`: the `--skill` label of every frame, when one is given.

Feedback: a teleoperator that declares `feedback_features` (robot observation keys, e.g. the
fingertip forces `finger{i}.force.{x,y,z}`) gets those values of every observation through
`send_feedback`. Output through `atomic_output`. A device fault or Ctrl-C mid-episode drops
that episode, publishes the completed ones (the card says "interrupted") and re-raises as
`RecordingInterrupted`; the robot is always disconnected (arm stopped, hand torque off).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset
from lerobot.robots import RobotConfig
from lerobot.robots.robot import Robot
from lerobot.teleoperators import TeleoperatorConfig
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.robot_utils import precise_sleep
from tqdm import tqdm

import lerobot_dexskills
import lerobot_dexskills.teleoperators  # noqa: F401  (registers the plugin's teleoperators for --teleop.type)
from conversions.card import write_card
from lerobot_dexskills.atomic_output import atomic_output
from lerobot_dexskills.features import HapticFeatureExtractor
from lerobot_dexskills.lean_saves import lean_saves
from lerobot_dexskills.layout import FEATURE_LAYOUT_VERSION
from lerobot_dexskills.recording import (FEATURES, REPORT_FILE, ROBOT_TYPE, RecordingInterrupted, RecordingResult,
                                         recording_card_kwargs)
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5AllegroConfig, raw_frame
from lerobot_dexskills.skills import skill as skill_named

@dataclass
class TeleopDevices:
    """`--teleop.*` and `--robot.*` of `dexskills record`, LeRobot's own device configs."""

    teleop: TeleoperatorConfig
    robot: RobotConfig = field(default_factory=UR5AllegroConfig)  # backend=auto: the rig when configured


TELEOP_FEATURES = {k: FEATURES[k] for k in ("observation.state", "observation.haptic_features", "action", "skill.index")}


def config_paths(config: object) -> list[Path]:
    """The paths a device config reads (e.g. a replayed dataset), which no output may overlap."""
    if not dataclasses.is_dataclass(config):
        return []
    values = [getattr(config, f.name) for f in dataclasses.fields(config)]
    return [Path(v) for v in values if isinstance(v, Path)]


def _feedback_keys(robot: Robot, teleop: Teleoperator) -> list[str]:
    keys = list(teleop.feedback_features)
    unknown = sorted(set(keys) - set(robot.observation_features))
    if unknown:
        raise ValueError(f"teleoperator {teleop.name!r} asks for feedback {unknown}, which robot {robot.name!r} "
                         f"does not observe (it observes {sorted(robot.observation_features)})")  # fmt: skip
    return keys


def _episode(robot: Robot, teleop: Teleoperator, steps: int, fps: int, task: str, skill_index: int | None,
             feedback_keys: list[str]) -> list[dict]:  # fmt: skip
    """One episode's frames, at `fps` in real time."""
    extractor = HapticFeatureExtractor("release")
    frames = []
    for _ in range(steps):
        start = time.perf_counter()
        obs = robot.get_observation()
        state, haptic = extractor.step(raw_frame(obs))
        sent = robot.send_action(teleop.get_action())
        if feedback_keys:
            teleop.send_feedback({k: obs[k] for k in feedback_keys})
        frame = {"observation.state": state.astype(np.float32), "observation.haptic_features": haptic.astype(np.float32),
                 "action": np.array([sent[k] for k in ACTION_KEYS], dtype=np.float32), "task": task,
                 "skill.index": np.array([-1 if skill_index is None else skill_index])}  # fmt: skip
        frames.append(frame)
        precise_sleep(max(0.0, 1.0 / fps - (time.perf_counter() - start)))
    return frames


def record_teleop(robot: Robot, teleop: Teleoperator, output: Path | str, *, episodes: int, episode_time_s: float,
                  task: str, skill: str | None = None, overwrite: bool = False, inputs: list[Path] = (),
                  repo_id: str = "local/dexskills_teleop", progress: bool = True) -> RecordingResult:  # fmt: skip
    """Record `episodes` episodes of `episode_time_s` from `teleop` on `robot` (both not yet
    connected; both are disconnected at the end) into the dataset root `output`."""
    if episodes < 1 or not episode_time_s > 0:
        raise ValueError(f"need --episodes >= 1 and --episode-time-s > 0, got {episodes} and {episode_time_s}")
    if not task:
        raise ValueError("--single-task: the task description every frame carries")
    skill_index = skill_named(skill).index if skill else None
    fps = robot.config.fps
    steps = max(1, round(episode_time_s * fps))
    counts = {task: {"attempts": 0, "successes": 0}}
    frames_total, interrupted, start = 0, None, time.perf_counter()
    inputs = [Path(lerobot_dexskills.__file__).parent, *inputs]
    with atomic_output(output, inputs, overwrite=overwrite, tool="dexskills record") as stage:
        dataset = LeRobotDataset.create(repo_id, fps, features=TELEOP_FEATURES, root=stage, robot_type=ROBOT_TYPE,
                                        use_videos=False)  # fmt: skip
        feedback_keys = _feedback_keys(robot, teleop)
        teleop.connect()  # first: the robot is live only once its commands can flow
        try:
            robot.connect()
            with lean_saves(dataset):
                for _ in tqdm(range(episodes), desc="teleoperated episodes", unit="episode", disable=not progress):
                    counts[task]["attempts"] += 1
                    for frame in _episode(robot, teleop, steps, fps, task, skill_index, feedback_keys):
                        dataset.add_frame(frame)
                    dataset.save_episode()
                    counts[task]["successes"] += 1
                    frames_total += steps
        except (KeyboardInterrupt, OSError, RuntimeError) as exc:  # HardwareFault is a RuntimeError
            interrupted = exc
            dataset.clear_episode_buffer()
            if dataset.num_episodes == 0:
                raise RecordingInterrupted(f"{_what(exc)} before any episode was recorded; nothing was written", None) from exc
        finally:
            teleop.disconnect()
            if robot.is_connected:
                robot.disconnect()
        dataset.finalize()
        result = RecordingResult(Path(output), counts, frames_total, time.perf_counter() - start, interrupted is not None)
        report = {"tasks": counts, "episodes_per_task": episodes, "interrupted": interrupted is not None,
                  "teleoperator": teleop.name, "robot_backend": _backend(robot),
                  "feature_layout_version": FEATURE_LAYOUT_VERSION, "frames": frames_total}  # fmt: skip
        (stage / REPORT_FILE).write_text(json.dumps(report, indent=2))
        write_card(dataset.meta, recording_card_kwargs(stage))
    if interrupted is not None:
        raise RecordingInterrupted(f"{_what(interrupted)}: {output} holds the {dataset.num_episodes} episodes "
                                   "completed before it", result) from interrupted  # fmt: skip
    return result


def _what(exc: BaseException) -> str:
    return "interrupted" if isinstance(exc, KeyboardInterrupt) else f"stopped by {type(exc).__name__}: {exc}"


def _backend(robot: Robot) -> str:
    resolved = getattr(robot.config, "resolved_backend", None)
    return resolved if isinstance(resolved, str) else type(robot).__name__
