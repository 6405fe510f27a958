"""Recording `ur5_allegro` in the release's layout: the observation processor step and the
dataset features and frames LeRobot's record loop builds from it."""

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.pipeline_features import aggregate_pipeline_dataset_features, create_initial_features
from lerobot.processor import ProcessorStepRegistry, RobotProcessorPipeline
from lerobot.utils.constants import ACTION, OBS_STR
from lerobot.utils.feature_utils import build_dataset_frame, combine_feature_dicts, hw_to_dataset_features

from lerobot_dexskills.features import canonical_ee_rotvec, fingertip_references
from lerobot_dexskills.layout import FEAT_EE_DIR, FEAT_EE_VEL, FEAT_FINGERTIP_POSE, FEATURE_NAMES, STATE_NAMES
from lerobot_dexskills.robots.ur5_allegro import (
    ACTION_KEYS,
    ReleaseObservationProcessorStep,
    UR5Allegro,
    UR5AllegroConfig,
    make_release_observation_processor,
    release_dataset_features,
)
from lerobot_dexskills.robots.ur5_allegro.processor import OBS_HAPTIC, RELEASE_NAMES


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    r = UR5Allegro(UR5AllegroConfig(id="rec", calibration_dir=tmp_path_factory.mktemp("cal")))
    r.connect()
    yield r
    r.disconnect()


def dataset_features(robot, pipeline):
    """What `lerobot_record.record` builds, then the release split."""
    return release_dataset_features(combine_feature_dicts(
        hw_to_dataset_features(robot.action_features, ACTION),
        aggregate_pipeline_dataset_features(pipeline, create_initial_features(observation=robot.observation_features)),
    ))  # fmt: skip


def test_step_gives_release_layout_from_real_observations(robot):
    assert len(set(RELEASE_NAMES)) == 27 + 83 and not set(RELEASE_NAMES) & set(robot.observation_features)
    assert ProcessorStepRegistry.get("dexskills_release_observation") is ReleaseObservationProcessorStep
    pipeline = make_release_observation_processor()
    pipeline.reset()
    up = dict.fromkeys(ACTION_KEYS, 0.0) | {"ee.delta.z": 0.01}
    for _ in range(8):
        robot.send_action(up)
        raw = robot.get_observation()
        out = pipeline(raw)
    assert set(out) == set(RELEASE_NAMES)
    state = np.array([out[n] for n in STATE_NAMES])
    feat = np.array([out[n] for n in FEATURE_NAMES])
    np.testing.assert_allclose(state[24:27], [raw[f"ee.pos.{a}"] for a in "xyz"])
    np.testing.assert_allclose(state[:4], [raw[f"finger0_joint{j}.pos"] for j in range(4)])
    # Fingertip quaternions go through in the release's (x, y, z, w) order, with the canonical sign.
    quat = np.array([raw[f"finger0.tip.{c}"] for c in ("qx", "qy", "qz", "qw")])
    reference = fingertip_references(canonical_ee_rotvec(np.array([raw[f"ee.rotvec.{a}"] for a in "xyz"])))[0]
    sign = 1.0 if quat @ reference >= 0 else -1.0
    np.testing.assert_allclose(feat[FEAT_FINGERTIP_POSE][3:7], sign * quat)
    # Rising 1 cm per step: the release's sign-reversed, lag-6 velocity and its direction.
    assert feat[FEAT_EE_VEL][2] == pytest.approx(-10 * 0.06, abs=0.01) and feat[FEAT_EE_DIR][2] == -1


def test_dataset_features_and_frames_in_release_layout(robot, tmp_path):
    pipeline = make_release_observation_processor()
    features = dataset_features(robot, pipeline)
    assert features["observation.state"]["names"] == STATE_NAMES and features["observation.state"]["shape"] == (27,)
    assert features[OBS_HAPTIC]["names"] == FEATURE_NAMES and features[OBS_HAPTIC]["shape"] == (83,)
    assert features[ACTION]["names"] == ACTION_KEYS
    # The record loop's path: observation -> pipeline -> build_dataset_frame -> add_frame.
    dataset = LeRobotDataset.create("local/rec_test", 20, features, root=tmp_path / "ds", robot_type=robot.name,
                                    use_videos=False)  # fmt: skip
    pipeline.reset()
    action = dict.fromkeys(ACTION_KEYS, 0.0) | {"ee.delta.x": 0.005}
    for _ in range(10):
        obs = pipeline(robot.get_observation())
        sent = robot.send_action(action)
        frame = build_dataset_frame(dataset.features, obs, prefix=OBS_STR)
        dataset.add_frame(frame | build_dataset_frame(dataset.features, sent, prefix=ACTION) | {"task": "reach"})
    dataset.save_episode()
    dataset.finalize()
    loaded = LeRobotDataset("local/rec_test", root=tmp_path / "ds")
    item = loaded[9]
    assert item["observation.state"].shape == (27,) and item[OBS_HAPTIC].shape == (83,)
    assert loaded.meta.features[OBS_HAPTIC]["names"] == FEATURE_NAMES


def test_cameras_default_to_none_and_lerobot_reads_them(robot):
    """LeRobot's `record()` sizes its image writers from `robot.cameras`."""
    assert robot.config.cameras == {} and robot.cameras == {}
    assert all(v is float for v in robot.observation_features.values())


def test_split_needs_the_step(robot):
    plain = RobotProcessorPipeline(steps=[])
    with pytest.raises(ValueError, match="ReleaseObservationProcessorStep"):
        dataset_features(robot, plain)
