"""lerobot_dexskills.features: synthetic unit tests and the matches found on the release."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lerobot_dexskills.features import (
    HapticFeatureExtractor, RawSignals, canonical_ee_rotvec, canonical_fingertip_quaternions, compute_features,
    fingertip_references, raw_from_release,
)
from lerobot_dexskills.layout import (
    FEAT_EE_ANGVEL, FEAT_EE_DIR, FEAT_EE_VEL, FEAT_FINGERTIP_POSE, FEAT_FINGERTIP_VEL, FEAT_POS_LOGCOV, FEAT_UNUSED,
    FEAT_VEL_LOGCOV, FEATURE_DIM, STATE_DIM, STATE_TACTILE_NORM,
)


def synthetic(T: int = 40, seed: int = 0) -> RawSignals:
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(T, 4, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    tips = np.concatenate([rng.normal(scale=0.05, size=(T, 4, 3)), quat], axis=-1)
    return RawSignals(
        hand_joints=rng.normal(size=(T, 16)),
        tactile_norm=rng.uniform(0.0293, 1, size=(T, 4)),
        contact=rng.integers(0, 2, size=(T, 4)).astype(float),
        ee_pos=np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0),
        ee_rotvec=0.5 + np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0),
        fingertip_pose=tips,
    )


def test_shapes_and_layout() -> None:
    state, feat = compute_features(synthetic())
    assert state.shape == (40, STATE_DIM) and feat.shape == (40, FEATURE_DIM)
    assert np.isfinite(feat).all() and (feat[:, FEAT_UNUSED] == 0).all()


def test_release_sign_and_lag() -> None:
    raw = synthetic()
    raw.ee_pos = np.outer(np.arange(40), [0.001, -0.004, 0.0])  # +1 mm, -4 mm per sample
    _, feat = compute_features(raw)
    np.testing.assert_allclose(feat[6:, FEAT_EE_VEL], np.tile([-0.06, 0.24, 0.0], (34, 1)), atol=1e-12)
    np.testing.assert_allclose(feat[3, FEAT_EE_VEL], [-0.03, 0.12, 0.0], atol=1e-12)  # padded: x[3] - x[0]
    assert (feat[0, FEAT_EE_VEL] == 0).all()
    assert (feat[6:, FEAT_EE_DIR] == [-1, 1, 0]).all()


def test_dead_band() -> None:
    raw = synthetic()
    raw.ee_pos = np.outer(np.arange(40), [0.019, 0.021, -0.021]) / 60  # 6 samples x 10 = 60
    _, feat = compute_features(raw)  # release velocities: -[0.019, 0.021, -0.021]
    assert (feat[6:, FEAT_EE_DIR] == [0, -1, 1]).all()


def test_physical_units() -> None:
    raw = synthetic()
    raw.ee_pos = np.outer(np.arange(40), [0.0015, 0.0005, 0.0])  # 0.03, 0.01 m/s at 20 Hz
    raw.ee_rotvec = np.outer(np.arange(40), [0.0, 0.0, 0.005])  # 0.1 rad/s about z
    _, feat = compute_features(raw, "physical")
    np.testing.assert_allclose(feat[6:, FEAT_EE_VEL], np.tile([0.03, 0.01, 0], (34, 1)), atol=1e-12)
    np.testing.assert_allclose(feat[6:, FEAT_EE_ANGVEL], np.tile([0, 0, 0.1], (34, 1)), atol=1e-12)
    assert (feat[6:, FEAT_EE_DIR] == [1, 0, 0]).all()  # dead-band 0.02 m/s


def turning_tips(T: int = 60) -> RawSignals:
    """Fingertips turning smoothly (0.6 rad about z) from their reference orientations, their
    quaternions' sign switched over samples 20-40 (all four at once, as in the release)."""
    raw = synthetic(T)
    turn = Rotation.from_rotvec(np.outer(np.linspace(0.0, 0.6, T), [0.0, 0.0, 1.0]))
    refs = fingertip_references(canonical_ee_rotvec(raw.ee_rotvec))
    for tip in range(4):
        raw.fingertip_pose[:, tip, 3:] = (Rotation.from_quat(refs[:, tip]) * turn).as_quat()
    raw.fingertip_pose[20:41, :, 3:] *= -1
    return raw


@pytest.mark.parametrize("convention", ["release", "physical"])
def test_quaternion_sign_switch(convention: str) -> None:
    """A switch of sign changes nothing: features equal those of the unswitched series."""
    raw = turning_tips()
    smooth = turning_tips()
    smooth.fingertip_pose[20:41, :, 3:] *= -1
    _, switched = compute_features(raw, convention)
    _, expected = compute_features(smooth, convention)
    np.testing.assert_allclose(switched, expected, rtol=0, atol=1e-9)
    quat = switched[:, FEAT_FINGERTIP_POSE].reshape(-1, 4, 7)[..., 3:]
    assert (np.einsum("tfk,tfk->tf", quat, fingertip_references(raw.ee_rotvec)) > 0).all()
    quat_vel = switched[:, FEAT_FINGERTIP_VEL].reshape(-1, 4, 7)[..., 3:]
    assert np.abs(quat_vel).max() < 1  # no spike (the switch's raw one is 10 * |2 q|)


def test_canonical_per_frame_is_idempotent() -> None:
    """Canonicalising released-convention frames needs no history and keeps canonical ones."""
    raw = turning_tips()
    _, feat = compute_features(raw)
    np.testing.assert_array_equal(canonical_fingertip_quaternions(feat), feat)
    flipped = feat.copy()
    flipped[:, FEAT_FINGERTIP_POSE.start + 3:FEAT_FINGERTIP_POSE.start + 7] *= -1
    np.testing.assert_allclose(canonical_fingertip_quaternions(flipped), feat, rtol=0, atol=1e-12)


def test_release_tactile_copy() -> None:
    raw = synthetic()
    release, _ = compute_features(raw)
    physical, _ = compute_features(raw, "physical")
    tactile = release[:, STATE_TACTILE_NORM]
    assert (tactile[:, 1] == tactile[:, 0]).all()
    assert (physical[:, STATE_TACTILE_NORM] == raw.tactile_norm).all()


def test_logcov_matches_definition() -> None:
    raw = synthetic()
    _, feat = compute_features(raw)
    cov = np.cov(raw.fingertip_pose[5, :, :3].T) + 1e-6 * np.eye(3)
    w, v = np.linalg.eigh(cov)
    logm = (v * np.log(w)) @ v.T
    np.testing.assert_allclose(feat[5, FEAT_POS_LOGCOV], logm[np.triu_indices(3)], atol=1e-10)
    assert np.isfinite(feat[:, FEAT_VEL_LOGCOV]).all()  # still hand: eps keeps the log finite


@pytest.mark.parametrize("convention", ["release", "physical"])
def test_online_equals_batch(convention: str) -> None:
    raw = synthetic()
    state, feat = compute_features(raw, convention)
    extractor = HapticFeatureExtractor(convention)
    for _ in range(2):  # reset() must start a fresh recording
        extractor.reset()
        for t in range(len(raw)):
            sample = {name: getattr(raw, name)[t] for name in RawSignals.__dataclass_fields__}
            np.testing.assert_array_equal(extractor.state_only(sample), state[t])  # and keeps nothing:
            s, f = extractor.step(sample)
            np.testing.assert_array_equal(s, state[t])
            np.testing.assert_array_equal(f, feat[t])  # the features are those of the steps alone


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("ee_pos", np.zeros((40, 4)), r"ee_pos: expected shape \[T,3\]"),
        ("fingertip_pose", np.zeros((40, 4, 4)), r"fingertip_pose: expected shape \[T,4,7\]"),
        ("hand_joints", np.full((40, 16), np.nan), "hand_joints: contains NaN"),
        ("contact", np.full((40, 4), 0.5), "contact: expected values 0 or 1"),
        ("tactile_norm", np.zeros((39, 4)), "different lengths"),
    ],
)
def test_validation(field: str, value: np.ndarray, match: str) -> None:
    kwargs = {name: getattr(synthetic(), name) for name in RawSignals.__dataclass_fields__}
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        RawSignals(**kwargs)


def test_bad_convention() -> None:
    with pytest.raises(ValueError, match="convention"):
        compute_features(synthetic(), "si")  # type: ignore[arg-type]


def test_release_long_horizon_matches(release: Path) -> None:
    """Over every LH recording (samples with full history): dims 0-8 and 12-70 and the
    state reproduce exactly; EE angular velocity only approximately (undocumented)."""
    for path in sorted((release / "LH_dataset").glob("data_*.pt")):
        d = torch.load(path, weights_only=True)
        state = d["state_input"][:, :STATE_DIM].numpy()
        feat = d["feature_input"][:, :FEATURE_DIM].numpy()
        new_state, new_feat = compute_features(raw_from_release(state, feat))
        np.testing.assert_array_equal(new_state, state)
        feat = canonical_fingertip_quaternions(feat.astype(np.float64))
        exact = np.r_[0:9, 12:71]
        np.testing.assert_allclose(new_feat[6:, exact], feat[6:, exact], rtol=0, atol=1e-12)
        angvel_err = np.abs(new_feat[6:, FEAT_EE_ANGVEL] - feat[6:, FEAT_EE_ANGVEL])
        assert angvel_err.max() < 0.2 and np.median(angvel_err) < 1e-3
        start_err = np.abs(new_feat[:6, FEAT_EE_VEL] - feat[:6, FEAT_EE_VEL])
        assert start_err.max() < 0.03  # padded start: the recordings start (nearly) at rest


def test_release_primitive_windows_match(release: Path) -> None:
    """A window and its target hold samples t+2 and t-4: the lag-6 velocities of the target
    frame 0 reproduce exactly (first file, 256 windows)."""
    d = torch.load(release / "dataset" / "data_0.pt", weights_only=True)
    s_in, s_out = d["state_input"].numpy(), d["state_output"].numpy()
    f_in, f_out = d["feature_input"].numpy(), d["feature_output"].numpy()
    for w in range(len(s_in)):
        state = np.stack([s_in[w, 2 * STATE_DIM:]] + [s_out[w, :STATE_DIM]] * 6)
        feat = np.stack([f_in[w, 2 * FEATURE_DIM:]] + [f_out[w, :FEATURE_DIM]] * 6)
        _, new = compute_features(raw_from_release(state, feat))
        released = canonical_fingertip_quaternions(f_out[w, :FEATURE_DIM].astype(np.float64))
        for sl in (FEAT_EE_DIR, FEAT_EE_VEL, FEAT_FINGERTIP_VEL):
            np.testing.assert_allclose(new[6, sl], released[sl], rtol=0, atol=1e-12)


def test_layout_version_is_stamped_and_checked() -> None:
    """Every release-layout writer stamps the version; a policy refuses any other (or none)."""
    from conversions.lerobot_format import FEATURES
    from lerobot_dexskills.layout import FEATURE_LAYOUT_VERSION, check_feature_layout, versioned_features
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
    from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy

    assert FEATURES["observation.haptic_features"]["feature_layout_version"] == FEATURE_LAYOUT_VERSION
    check_feature_layout(FEATURE_LAYOUT_VERSION, FEATURES, "converted")
    old = versioned_features(FEATURES) | {"observation.haptic_features": {"dtype": "float32", "shape": (83,)}}
    with pytest.raises(ValueError, match="no feature layout version .* the policy expects version 3"):
        check_feature_layout(FEATURE_LAYOUT_VERSION, old, "the dataset D")

    class Meta:
        fps, episodes, root = 20, None, "OLD"
        features = {**FEATURES, "observation.haptic_features": FEATURES["observation.haptic_features"] | {"feature_layout_version": 2}}

    with pytest.raises(ValueError, match="the dataset OLD has feature layout version 2, the policy expects version 3"):
        config = DexSkillsConfig(device="cpu", encoder_dims=(8,), latent_dim=8, label_decoder_dims=(8,))
        config.input_features = {k: PolicyFeature(FeatureType.STATE, (n,)) for k, n in
                                 (("observation.state", 27), ("observation.haptic_features", 83))}
        config.output_features = {"action": PolicyFeature(FeatureType.ACTION, (18,))}
        DexSkillsPolicy(config, dataset_meta=Meta())


def test_online_sensor_glitch_holds_the_last_reading() -> None:
    """A NaN reading mid-recording is held at the last finite one (a fault), as if the sensor had
    repeated itself; on the first sample there is nothing to hold: a clear error."""
    raw = synthetic()
    names = list(RawSignals.__dataclass_fields__)
    frames = [{n: getattr(raw, n)[t].copy() for n in names} for t in range(10)]
    expected = [{n: v.copy() for n, v in f.items()} for f in frames]
    frames[5]["tactile_norm"][2] = np.nan
    frames[5]["hand_joints"][:] = np.inf
    expected[5]["tactile_norm"][2] = frames[4]["tactile_norm"][2]
    expected[5]["hand_joints"] = frames[4]["hand_joints"]
    glitchy, clean = HapticFeatureExtractor(), HapticFeatureExtractor()
    for f, e in zip(frames, expected):
        s, feat = glitchy.step(f)
        s0, feat0 = clean.step(e)
        assert np.isfinite(s).all() and np.isfinite(feat).all()
        np.testing.assert_array_equal(s, s0)
        np.testing.assert_array_equal(feat, feat0)
    assert glitchy.faults == 1 and clean.faults == 0
    first = {**frames[0], "ee_pos": np.full(3, np.nan)}
    with pytest.raises(ValueError, match="ee_pos: the first sample of a recording has NaN"):
        HapticFeatureExtractor().step(first)


@pytest.mark.parametrize("convention", ["release", "physical"])
def test_deferred_features_equal_the_per_step_ones(convention: str) -> None:
    """`remember` + `step_deferred` + `deferred_features` (a recording's path) give `step`'s
    numbers bit for bit, also for samples that start mid-history; mixing the two is refused."""
    raw = synthetic()
    rows = [{name: getattr(raw, name)[t] for name in RawSignals.__dataclass_fields__} for t in range(len(raw))]
    online, deferred = HapticFeatureExtractor(convention), HapticFeatureExtractor(convention)
    expected = [online.step(r)[1] for r in rows]
    for r in rows[:4]:
        deferred.remember(r)  # the history a prepared start leaves
    states = [deferred.step_deferred(r) for r in rows[4:20]]
    with pytest.raises(RuntimeError, match="deferred"):
        deferred.step(rows[20])
    np.testing.assert_array_equal(deferred.deferred_features(), np.stack(expected[4:20]))
    np.testing.assert_array_equal(np.stack(states), compute_features(raw, convention)[0][4:20])
    for r in rows[20:]:
        deferred.step_deferred(r)
    np.testing.assert_array_equal(deferred.deferred_features(), np.stack(expected[20:]))  # continues the history
    assert deferred.deferred_features().shape == (0, 83)
