"""Recording `ur5_allegro` in the release's layout: a robot observation processor step.

The robot observes flat `key: float` signals (`OBSERVATION_KEYS`); the release stores
`observation.state` (27) and `observation.haptic_features` (83), computed from such
signals over time by `lerobot_dexskills.features`. `ReleaseObservationProcessorStep`
does that online, one observation per call, through `raw_frame`, the same function the
`dexskills_sim` env uses, so recordings and the env agree by construction.

LeRobot's record loop fills dataset vectors by dimension name (`build_dataset_frame`), so
the step outputs one float per layout name (`layout.STATE_NAMES` + `layout.FEATURE_NAMES`,
all distinct). `lerobot-record`'s feature builder (`hw_to_dataset_features`) folds every
float into a single `observation.state`; `release_dataset_features` splits that back
into the release's two vectors before the dataset is created:

    pipeline = make_release_observation_processor()
    features = release_dataset_features(aggregate_pipeline_dataset_features(
        pipeline, create_initial_features(observation=robot.observation_features)))

and pass `pipeline` as `robot_observation_processor` to LeRobot's `record` / `record_loop`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry, RobotProcessorPipeline
from lerobot.processor.converters import observation_to_transition, transition_to_observation
from lerobot.utils.constants import OBS_STATE

from lerobot_dexskills.features import Convention, HapticFeatureExtractor
from lerobot_dexskills.layout import FEATURE_NAMES, FINGERS, STATE_NAMES, XYZ
from lerobot_dexskills.robots.ur5_allegro.ur5_allegro import OBSERVATION_KEYS, QUAT

OBS_HAPTIC = "observation.haptic_features"
RELEASE_NAMES: list[str] = STATE_NAMES + FEATURE_NAMES
_ROBOT_KEYS = frozenset(OBSERVATION_KEYS)


def raw_frame(obs: dict[str, Any]) -> dict[str, np.ndarray]:
    """The `features.RawSignals` fields of one `ur5_allegro` observation."""
    return {
        "hand_joints": np.array([obs[f"{f}_joint{j}.pos"] for f in FINGERS for j in range(4)]),
        "tactile_norm": np.array([obs[f"{f}.tactile_norm"] for f in FINGERS]),
        "contact": np.array([obs[f"{f}.contact"] for f in FINGERS]),
        "ee_pos": np.array([obs[f"ee.pos.{a}"] for a in XYZ]),
        "ee_rotvec": np.array([obs[f"ee.rotvec.{a}"] for a in XYZ]),
        "fingertip_pose": np.array([[obs[f"{f}.tip.{c}"] for c in (*XYZ, *QUAT)] for f in FINGERS]),
    }


@ProcessorStepRegistry.register("dexskills_release_observation")
@dataclass
class ReleaseObservationProcessorStep(ObservationProcessorStep):
    """`ur5_allegro` observation -> the release's 27 state and 83 feature values, by name.

    Stateful (the features need the last 6 samples): `reset()` starts a new recording.
    Keys that are not robot signals (e.g. camera images) pass through unchanged.
    """

    convention: Convention = "release"
    _extractor: HapticFeatureExtractor = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._extractor = HapticFeatureExtractor(self.convention)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        state, features = self._extractor.step(raw_frame(observation))
        others = {k: v for k, v in observation.items() if k not in _ROBOT_KEYS}
        return others | dict(zip(RELEASE_NAMES, np.concatenate([state, features]).tolist(), strict=True))

    def reset(self) -> None:
        self._extractor.reset()

    def get_config(self) -> dict[str, Any]:
        return {"convention": self.convention}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        observation = features.get(PipelineFeatureType.OBSERVATION, {})
        others = {k: v for k, v in observation.items() if k not in _ROBOT_KEYS}
        return features | {PipelineFeatureType.OBSERVATION: others | dict.fromkeys(RELEASE_NAMES, float)}


def release_dataset_features(dataset_features: dict[str, dict]) -> dict[str, dict]:
    """Dataset features with the step's values as the release's `observation.state` (27)
    and `observation.haptic_features` (83), instead of LeRobot's single state vector."""
    state = dataset_features.get(OBS_STATE)
    if state is None or set(state["names"]) != set(RELEASE_NAMES):
        raise ValueError(f"{OBS_STATE} must hold exactly the {len(RELEASE_NAMES)} values of "
                         "ReleaseObservationProcessorStep (is the step in the robot observation pipeline?)")  # fmt: skip
    vector = lambda names: {"dtype": "float32", "shape": (len(names),), "names": list(names)}  # noqa: E731
    return dataset_features | {OBS_STATE: vector(STATE_NAMES), OBS_HAPTIC: vector(FEATURE_NAMES)}


def make_release_observation_processor(convention: Convention = "release") -> RobotProcessorPipeline:
    """The robot observation pipeline for recording in the release's layout (LeRobot's
    default one, `make_default_robot_observation_processor`, with this step)."""
    return RobotProcessorPipeline(steps=[ReleaseObservationProcessorStep(convention)],
                                  to_transition=observation_to_transition, to_output=transition_to_observation,
                                  name="dexskills_robot_observation_processor")  # fmt: skip
