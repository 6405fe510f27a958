"""The release's 27-d state and 83-d haptic features, computed from raw robot signals.

New recordings (simulated or real) must look like the released frames to models trained
on them, so this module rebuilds the features in the release's layout
(`lerobot_dexskills.layout`) from 20 Hz raw signals. Two conventions:

* ``"release"`` reproduces the released data, quirks included but for one (below):
  velocities are ``-10 * (x[t] - x[t-6])`` (a 6-sample lag, sign reversed, scaled as if
  the lag were 0.1 s), fingertip "velocities" are ``10 * |x[t] - x[t-6]|`` of the 7 pose
  numbers, the EE direction applies the 0.02 dead-band to those scaled values, and
  tactile norm 1 is a copy of norm 0 (dims 16 and 17 are equal in every released frame).
* ``"physical"`` uses the same 6-sample lag but SI units and signs: m/s, rad/s (the
  rotation vector of R[t] R[t-6]^-1 over 0.3 s), signed fingertip velocities and the
  quaternion derivative with sign flips removed; the dead-band is 0.02 m/s, as in the
  paper; all four tactile norms are kept.

Orientations (both conventions): a rotation has two quaternions (q and -q) and, beyond pi,
two rotation vectors (r and r (1 - 2 pi / |r|)); a fixed choice flips somewhere, and where
it flips a model sees a jump in the pose dims and a spike in the velocity dims. The
release's fingertip quaternions switch sign (all four at once) between frames of one
recording (a spike of up to 20 in 16 velocity dims in 4.7% of primitive frames); the
simulator's fingers-down hand sits exactly at |r| = pi, where scipy's rotation vector
wraps (angular-velocity spikes of 62.8 in wipes). Every frame this module returns is
canonical, with every flip tied to one orientation of the hand that nothing reaches:

* the EE rotation vector is the one whose quaternion lies in the hemisphere of
  `EE_QUATERNION_REFERENCE` (`canonical_ee_rotvec`; |r| may exceed pi), and the release
  convention's angular velocity compares it with the representative of the lagged
  rotation nearest to it, so the difference never spans a wrap;
* each fingertip quaternion is the one in the hemisphere of its reference
  `FINGERTIP_HAND_REFERENCE` expressed in the hand's frame (`fingertip_references`), so
  it turns with the hand and the sign never depends on where the hand points; its
  velocity is computed as if no sign had switched.

The references are chosen so that every released frame keeps its values (the release's
quaternions lie at least 0.64 (EE) and 0.57 (fingertips, hand frame) from their
hemisphere's edge, so converted datasets are unchanged by this choice), and the
simulator's hand orientations (palm down, fingers down, side grasp tilted up to 2.3 rad
for pouring) at least 0.34 from the EE hemisphere's edge (40 degrees of rotation). The
layout version (`layout.FEATURE_LAYOUT_VERSION`) records this form.

Start of a recording: a sample with fewer than 6 samples of history uses the first
sample as its history, as if the robot rested before recording started (velocity 0 at
t = 0). The released long-horizon recordings start at rest and agree with this to noise
level; their pre-recording frames (in the first windows only) hold a stale history from
an earlier recording, which cannot and should not be reproduced.

Dims 9-11 (EE angular velocity): the release's values are only approximately
``-10 * (r[t] - r[t-6])`` of its rotation vectors (off by up to 0.18 while the wrist turns
fast); the exact source is not in the release, and this module uses that difference.

Dims 71-82 (triu of the log covariance of fingertip positions / velocities): the release
does not document them and no tested definition reproduces them (see
examples/verify_features.py). This module uses ``triu(logm(cov + 1e-6 I))`` of the
covariance of the 4 fingertips' xyz (positions for 71-76, velocities for 77-82): a
well-defined stand-in whose values differ from the release's.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.layout import (
    FEAT_EE_ANGVEL,
    FEAT_EE_DIR,
    FEAT_EE_ROTVEC,
    FEAT_EE_VEL,
    FEAT_FINGERTIP_POSE,
    FEAT_FINGERTIP_VEL,
    FEAT_POS_LOGCOV,
    FEAT_VEL_LOGCOV,
    FEATURE_DIM,
    FPS,
    STATE_CONTACT,
    STATE_DIM,
    STATE_EE_POS,
    STATE_HAND_JOINTS,
    STATE_TACTILE_NORM,
)

logger = logging.getLogger(__name__)

Convention = Literal["release", "physical"]
LAG = 6  # samples between the two poses a velocity compares
RELEASE_SCALE = 10.0  # the release divides by 0.1 s although 6 samples are 0.3 s
DEAD_BAND = 0.02  # |velocity| below this is direction 0
COV_EPS = 1e-6  # floor added to the covariance so its log exists when fingertips are still
_TRIU = np.triu_indices(3)
# The hand orientation (x, y, z, w) farthest from every orientation the release and the
# simulator's tasks reach (a maximin over their quaternions, see the module docstring).
EE_QUATERNION_REFERENCE = np.array([0.387, 0.0, 0.311, 0.868])
# Per fingertip, its reference orientation relative to the hand, q_ee^-1 q_tip (x, y, z, w):
# the maximin over the release's (signed as converted) and the simulator's quaternions.
FINGERTIP_HAND_REFERENCE = np.array([
    [0.191, 0.172, -0.229, 0.939],
    [0.244, 0.185, -0.154, 0.940],
    [0.255, 0.129, -0.173, 0.943],
    [-0.360, 0.414, -0.781, -0.298],
])

_SHAPES: dict[str, tuple[int, ...]] = {
    "hand_joints": (16,),
    "tactile_norm": (4,),
    "contact": (4,),
    "ee_pos": (3,),
    "ee_rotvec": (3,),
    "fingertip_pose": (4, 7),
}


@dataclass
class RawSignals:
    """Time series at 20 Hz (first axis T) of what the robot measures.

    `tactile_norm` is on the release's scale [0.0293, 1]; `contact` is 0/1;
    `fingertip_pose` is position (3) then unit quaternion (4) per fingertip, the quaternion
    in the release's order (x, y, z, w), scalar last: in the released recordings,
    R(ee)^-1 R(tip) read that way turns with the finger's flexion (joints 1-3), read as
    (w, x, y, z) it follows the end-effector's motion instead (`quat_0..3` = x, y, z, w).
    """

    hand_joints: np.ndarray  # [T,16] rad
    tactile_norm: np.ndarray  # [T,4]
    contact: np.ndarray  # [T,4]
    ee_pos: np.ndarray  # [T,3] m
    ee_rotvec: np.ndarray  # [T,3] rad
    fingertip_pose: np.ndarray  # [T,4,7]

    def __post_init__(self) -> None:
        lengths = set()
        for name, shape in _SHAPES.items():
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.ndim != 1 + len(shape) or value.shape[1:] != shape or len(value) == 0:
                raise ValueError(f"RawSignals.{name}: expected shape [T,{','.join(map(str, shape))}] "
                                 f"with T >= 1, got {list(value.shape)}")
            if not np.isfinite(value).all():
                raise ValueError(f"RawSignals.{name}: contains NaN or inf")
            lengths.add(len(value))
            setattr(self, name, value)
        if len(lengths) > 1:
            raise ValueError(f"RawSignals: fields have different lengths T: "
                             f"{ {n: len(getattr(self, n)) for n in _SHAPES} }")
        if not np.isin(self.contact, (0.0, 1.0)).all():
            raise ValueError("RawSignals.contact: expected values 0 or 1")

    def __len__(self) -> int:
        return len(self.ee_pos)


def raw_from_release(state: np.ndarray, features: np.ndarray) -> RawSignals:
    """The raw signals contained in released frames `state [T,27]`, `features [T,83]`."""
    return RawSignals(
        hand_joints=state[:, STATE_HAND_JOINTS],
        tactile_norm=state[:, STATE_TACTILE_NORM],
        contact=state[:, STATE_CONTACT],
        ee_pos=state[:, STATE_EE_POS],
        ee_rotvec=features[:, FEAT_EE_ROTVEC],
        fingertip_pose=features[:, FEAT_FINGERTIP_POSE].reshape(-1, 4, 7),
    )


def _lagged(raw: RawSignals) -> RawSignals:
    """The samples x[t - LAG], with the first sample standing in for the history before it."""
    index = np.maximum(np.arange(len(raw)) - LAG, 0)
    return RawSignals(**{name: getattr(raw, name)[index] for name in _SHAPES})


def _triu_logcov(points: np.ndarray) -> np.ndarray:
    """[T,4,3] -> [T,6]: triu (row-major) of logm(cov over the 4 fingertips + eps I)."""
    centred = points - points.mean(axis=1, keepdims=True)
    cov = np.einsum("tfi,tfj->tij", centred, centred) / (points.shape[1] - 1) + COV_EPS * np.eye(3)
    eigval, eigvec = np.linalg.eigh(cov)
    logm = np.einsum("tik,tk,tjk->tij", eigvec, np.log(eigval), eigvec)
    return logm[:, *_TRIU]


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions, broadcast over leading axes."""
    (ax, ay, az, aw), (bx, by, bz, bw) = np.moveaxis(a, -1, 0), np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)  # fmt: skip


def _rotvec_quat(rotvec: np.ndarray) -> np.ndarray:
    """[..., 3] rotation vectors -> [..., 4] (x, y, z, w) quaternions, w = cos(|r| / 2) (any |r|)."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    return np.concatenate([0.5 * np.sinc(angle / (2 * np.pi)) * rotvec, np.cos(angle / 2)], axis=-1)


def _other_branch(rotvec: np.ndarray) -> np.ndarray:
    """The rotation vector of the same rotation with the other quaternion sign: r (1 - 2 pi / |r|)."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    return rotvec * (1 - 2 * np.pi / np.where(angle > 0, angle, 1.0))


def canonical_ee_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """[..., 3] EE rotation vectors on the branch whose quaternion lies in the hemisphere of
    `EE_QUATERNION_REFERENCE` (values already on it are returned bit for bit; idempotent)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    flip = (_rotvec_quat(rotvec) @ EE_QUATERNION_REFERENCE < 0)[..., None]
    return np.where(flip, _other_branch(rotvec), rotvec)


def fingertip_references(ee_rotvec: np.ndarray) -> np.ndarray:
    """[..., 3] canonical EE rotation vectors -> [..., 4, 4]: each fingertip's reference
    quaternion in the base frame, `FINGERTIP_HAND_REFERENCE` turned with the hand."""
    return _quat_mul(_rotvec_quat(ee_rotvec)[..., None, :], FINGERTIP_HAND_REFERENCE)


def _velocities(raw: RawSignals, then: RawSignals, convention: Convention
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """EE linear, EE angular and fingertip [T,4,7] velocities of `raw` against `then`, the
    samples LAG earlier, in the chosen convention (EE rotation vectors canonical)."""
    pose, pose_then = raw.fingertip_pose, then.fingertip_pose
    if convention == "release":
        rotvec_then, other = then.ee_rotvec, _other_branch(then.ee_rotvec)
        nearer = np.linalg.norm(other - raw.ee_rotvec, axis=-1) < np.linalg.norm(rotvec_then - raw.ee_rotvec, axis=-1)
        rotvec_then = np.where(nearer[:, None], other, rotvec_then)  # never a difference across a wrap
        return (-RELEASE_SCALE * (raw.ee_pos - then.ee_pos),
                -RELEASE_SCALE * (raw.ee_rotvec - rotvec_then),
                RELEASE_SCALE * np.abs(pose - pose_then))
    if convention != "physical":
        raise ValueError(f"convention must be 'release' or 'physical', got {convention!r}")
    dt = LAG / FPS
    rotation = Rotation.from_rotvec(raw.ee_rotvec)
    angvel = (rotation * Rotation.from_rotvec(then.ee_rotvec).inv()).as_rotvec() / dt
    quat_then = pose_then[..., 3:]
    quat_then = quat_then * np.where(np.sum(pose[..., 3:] * quat_then, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    tip_vel = np.concatenate([pose[..., :3] - pose_then[..., :3], pose[..., 3:] - quat_then], axis=-1) / dt
    return (raw.ee_pos - then.ee_pos) / dt, angvel, tip_vel


def canonical_fingertip_quaternions(features: np.ndarray, convention: Convention = "release") -> np.ndarray:
    """Haptic features [..., 83] with each fingertip quaternion q replaced by +-q, the one
    in the hemisphere of its reference turned with the hand (`fingertip_references` of the
    frame's EE rotation vector, dims 6-8), and its velocity dims made free of sign flips
    between t-6 and t (a copy; idempotent).

    Per frame, no history needed: in the release convention the velocity is v = 10|a - b|
    of unit quaternions a (now) and b (6 samples ago), so |a - b|^2 = sum (v/10)^2 > 2
    exactly when a.b < 0, a sign flip; the flip-free 10|a + b| is then |20|a| - v| per
    component (exact while a_i - b_i has the sign of a_i, as it does when b is near -a).
    The physical convention's derivative is already flip-free: it turns with q's sign."""
    out = np.array(features, copy=True)
    pose = out[..., FEAT_FINGERTIP_POSE].reshape(*out.shape[:-1], 4, 7)
    vel = out[..., FEAT_FINGERTIP_VEL].reshape(*out.shape[:-1], 4, 7)
    quat, quat_vel = pose[..., 3:], vel[..., 3:]
    reference = fingertip_references(canonical_ee_rotvec(out[..., FEAT_EE_ROTVEC]))
    sign = np.where(np.sum(quat * reference, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    if convention == "release":
        flipped = (np.square(quat_vel, dtype=np.float64).sum(-1) > 2 * RELEASE_SCALE**2)[..., None]
        quat_vel[...] = np.where(flipped, np.abs(2 * RELEASE_SCALE * np.abs(quat) - quat_vel), quat_vel)
    else:
        quat_vel *= sign
    quat *= sign
    out[..., FEAT_FINGERTIP_POSE] = pose.reshape(*out.shape[:-1], 28)
    out[..., FEAT_FINGERTIP_VEL] = vel.reshape(*out.shape[:-1], 28)
    return out


def compute_features(raw: RawSignals, convention: Convention = "release") -> tuple[np.ndarray, np.ndarray]:
    """State [T,27] and haptic features [T,83] in the release's layout (see module doc)."""
    raw = _canonical(raw)
    return _features(raw, _lagged(raw), convention)


def _canonical(raw: RawSignals) -> RawSignals:
    """`raw` with its EE rotation vectors on the canonical branch (`canonical_ee_rotvec`)."""
    return replace(raw, ee_rotvec=canonical_ee_rotvec(raw.ee_rotvec))


def _features(raw: RawSignals, then: RawSignals, convention: Convention) -> tuple[np.ndarray, np.ndarray]:
    """`compute_features` of the samples `raw`, given the samples LAG earlier `then`."""
    ee_vel, ee_angvel, tip_vel = _velocities(raw, then, convention)
    state = _state(raw, convention)
    feat = np.zeros((len(raw), FEATURE_DIM))  # dims 12-14 stay 0, as released
    feat[:, FEAT_EE_DIR] = np.where(ee_vel > DEAD_BAND, 1.0, np.where(ee_vel < -DEAD_BAND, -1.0, 0.0))
    feat[:, FEAT_EE_VEL] = ee_vel
    feat[:, FEAT_EE_ROTVEC] = raw.ee_rotvec
    feat[:, FEAT_EE_ANGVEL] = ee_angvel
    feat[:, FEAT_FINGERTIP_POSE] = raw.fingertip_pose.reshape(len(raw), -1)
    feat[:, FEAT_FINGERTIP_VEL] = tip_vel.reshape(len(raw), -1)
    feat[:, FEAT_POS_LOGCOV] = _triu_logcov(raw.fingertip_pose[..., :3])
    feat[:, FEAT_VEL_LOGCOV] = _triu_logcov(tip_vel[..., :3])
    return state, canonical_fingertip_quaternions(feat, convention)


def _state(raw: RawSignals, convention: Convention) -> np.ndarray:
    """`compute_features`' state [T,27] of the samples `raw`: no history needed."""
    tactile = raw.tactile_norm.copy()
    if convention == "release":
        tactile[:, 1] = tactile[:, 0]
    state = np.zeros((len(raw), STATE_DIM))
    state[:, STATE_HAND_JOINTS] = raw.hand_joints
    state[:, STATE_TACTILE_NORM] = tactile
    state[:, STATE_CONTACT] = raw.contact
    state[:, STATE_EE_POS] = raw.ee_pos
    return state


class HapticFeatureExtractor:
    """Online `compute_features`: one raw sample in, that sample's state and features out.

    It keeps the last LAG + 1 samples and evaluates the batch formulas on the newest one
    only, against the oldest kept (its lagged sample): online and batch results are
    identical by construction, at the cost of one row per step.

    A caller that needs each step's state now and the features only later (a scripted
    recording: its expert acts on the state) calls `step_deferred` per sample and
    `deferred_features()` at the end: one batch evaluation of the same formulas, the same
    numbers, at a fraction of the per-row cost.
    """

    def __init__(self, convention: Convention = "release") -> None:
        self.convention: Convention = convention
        self._history: deque[RawSignals] = deque(maxlen=LAG + 1)
        self._deferred: list[RawSignals] = []  # samples whose features `deferred_features` owes
        self._context: list[RawSignals] = []  # the history before the first of them
        self.faults = 0  # samples with a non-finite reading, held at the last finite one

    def reset(self) -> None:
        """Forget the history: the next sample starts a new recording."""
        self._history.clear()
        self._deferred, self._context = [], []

    def _held(self, frame: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The sample with non-finite readings (a sensor glitch) replaced by the last sample's
        values, counted in `faults`: online, a glitch must not stop the robot. With no earlier
        sample there is nothing safe to hold: a clear error."""
        out, bad = {}, []
        for name in _SHAPES:
            value = np.array(frame[name], dtype=np.float64)
            finite = np.isfinite(value)
            if not finite.all():
                if not self._history:
                    raise ValueError(f"{name}: the first sample of a recording has NaN/inf readings; "
                                     "there is no earlier reading to hold")
                value = np.where(finite, value, getattr(self._history[-1], name)[0])
                bad.append(name)
            out[name] = value
        if bad:
            self.faults += 1
            logger.warning("haptic features: non-finite %s; holding the last finite reading", ", ".join(bad))
        return out

    def step(self, frame: Mapping[str, np.ndarray] | RawSignals) -> tuple[np.ndarray, np.ndarray]:
        """Add one sample (RawSignals field names -> per-sample arrays, or a RawSignals of
        length 1) and return its `state [27]` and `features [83]`."""
        if self._deferred:
            raise RuntimeError("step: features are deferred since the last reset; call deferred_features() first")
        sample = self._sample(frame)
        self._history.append(sample)
        state, feat = _features(sample, self._history[0], self.convention)
        return state[0], feat[0]

    def remember(self, frame: Mapping[str, np.ndarray] | RawSignals) -> None:
        """Add one sample to the history only: `step` without its result, for samples whose
        features nobody reads but whose motion the next ones' velocities compare against."""
        if self._deferred:
            raise RuntimeError("remember: features are deferred since the last reset; call deferred_features() first")
        self._history.append(self._sample(frame))

    def step_deferred(self, frame: Mapping[str, np.ndarray] | RawSignals) -> np.ndarray:
        """Add one sample as `step` does and return its `state [27]`; its features come later,
        from `deferred_features()`."""
        sample = self._sample(frame)
        if not self._deferred:
            self._context = list(self._history)
        self._history.append(sample)
        self._deferred.append(sample)
        return _state(sample, self.convention)[0]

    def deferred_features(self) -> np.ndarray:
        """The `features [N, 83]` `step` would have returned for the N samples added by
        `step_deferred` since the last call (or reset), in one batch; then none are owed."""
        if not self._deferred:
            return np.zeros((0, FEATURE_DIM))
        samples = self._context + self._deferred
        raw = RawSignals(**{name: np.concatenate([getattr(x, name) for x in samples]) for name in _SHAPES})
        _, feat = _features(raw, _lagged(raw), self.convention)  # every sample is canonical already
        owed = len(self._deferred)
        self._deferred, self._context = [], []
        return feat[-owed:]

    def _sample(self, frame: Mapping[str, np.ndarray] | RawSignals) -> RawSignals:
        """One sample as the history keeps it: held where non-finite, EE rotation canonical."""
        if isinstance(frame, RawSignals):
            if len(frame) != 1:
                raise ValueError(f"step takes one sample, got a RawSignals of length {len(frame)}")
            return _canonical(frame)
        held = self._held_row(frame)
        held["ee_rotvec"] = canonical_ee_rotvec(held["ee_rotvec"])  # `_canonical`, validating once
        return RawSignals(**held)

    def _held_row(self, frame: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """`_held(frame)` as one-row arrays [1, ...], the RawSignals fields of one sample."""
        missing = set(_SHAPES) - set(frame)
        if missing:
            raise ValueError(f"step: frame lacks {sorted(missing)}")
        return {name: value[None] for name, value in self._held(frame).items()}

    def state_only(self, frame: Mapping[str, np.ndarray]) -> np.ndarray:
        """The `state [27]` that `step(frame)` would return, without the features and without
        keeping the sample: for frames whose features nobody reads (the experts that prepare
        an episode's start act on the state), at a fraction of `step`'s cost."""
        return _state(RawSignals(**self._held_row(frame)), self.convention)[0]
