"""The `ur5_allegro` LeRobot robot: UR5 + Allegro + tactile fingertips, sim or hardware.

Observations follow LeRobot's flat `key: float` convention (see `OBSERVATION_KEYS`);
actions are the paper's `a = [ΔEE, ΔFingertip]` (`ACTION_KEYS`):

- `ee.delta.{x,y,z}`: flange translation (m, base frame), `ee.delta.{rx,ry,rz}`: flange
  rotation (rotation vector, rad, base frame, applied on the left);
- `finger{i}.delta.{x,y,z}`: fingertip translation (m) in the palm frame.

Increments accumulate on a target pose that always stays reachable (the target is reset
to what the IK achieved), and the IK turns it into joint targets each control step.
Safety, enforced here and logged whenever it changes an action: non-finite actions are
refused (the robot holds its target), increments are capped, the flange stays inside the
workspace box, joints inside their limits, a fingertip above the force limit does not
push further into its contact, and the arm is compliant to what it pushes through the
fingertips: once the net fingertip force passes `push_onset_n`, the flange may move
into the contact only as fast as the margin to `max_push_force_n` allows, and backs off
above it (an admittance law), so the arm's motion never crushes what the fingers touch.
A grasp's squeeze is internal (the fingertip forces cancel) and a held object's weight
stays below the onset, so neither trips it. `send_action` returns the increments actually applied.
"""

from __future__ import annotations

import json
import logging
import sys
import weakref
from functools import cached_property
from pathlib import Path

import numpy as np
from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError
from scipy.spatial.transform import Rotation

from lerobot_dexskills.layout import FINGERS, XYZ
from lerobot_dexskills.robots.ur5_allegro.backend import Ur5AllegroBackend
from lerobot_dexskills.robots.ur5_allegro.config_ur5_allegro import UR5AllegroConfig
from lerobot_dexskills.robots.ur5_allegro.tactile import TactileFilter
from lerobot_dexskills.sim.kinematics import N_ARM, Ur5AllegroKinematics

logger = logging.getLogger(__name__)

QUAT = ("qx", "qy", "qz", "qw")  # the release's fingertip quaternion order (see `features.RawSignals`)
EE_ACTION_KEYS = [f"ee.delta.{a}" for a in (*XYZ, "rx", "ry", "rz")]
FINGERTIP_ACTION_KEYS = [f"{f}.delta.{a}" for f in FINGERS for a in XYZ]
ACTION_KEYS = EE_ACTION_KEYS + FINGERTIP_ACTION_KEYS
OBSERVATION_KEYS = (
    [f"ee.pos.{a}" for a in XYZ]
    + [f"ee.rotvec.{a}" for a in XYZ]
    + [f"ee.vel.{a}" for a in XYZ]
    + [f"ee.angvel.{a}" for a in XYZ]
    + [f"{f}_joint{j}.pos" for f in FINGERS for j in range(4)]
    + [f"{f}.tip.{c}" for f in FINGERS for c in (*XYZ, *QUAT)]
    + [f"{f}.force.{a}" for f in FINGERS for a in XYZ]
    + [f"{f}.tactile_norm" for f in FINGERS]
    + [f"{f}.contact" for f in FINGERS]
)

_CONNECTED: weakref.WeakSet[UR5Allegro] = weakref.WeakSet()


def connected_robots() -> list[UR5Allegro]:
    """The connected `ur5_allegro` robots of this process: how an in-process teleoperator
    (`dexskills_expert`) reaches the robot `lerobot-record` built, which it is never handed."""
    return list(_CONNECTED)


def _action_vector(action) -> np.ndarray:
    """The action dict as 18 floats in `ACTION_KEYS` order; a missing, unknown (a misspelled key
    would otherwise be ignored silently) or non-numeric entry is an error naming it."""
    if not isinstance(action, dict):
        raise TypeError(f"ur5_allegro action must be a dict {{key: float}} with keys {list(ACTION_KEYS)}, got {type(action).__name__}")
    missing = [key for key in ACTION_KEYS if key not in action]
    if missing:
        raise KeyError(f"ur5_allegro action lacks {missing}; expected keys {list(ACTION_KEYS)}")
    unknown = sorted(set(action) - set(ACTION_KEYS))
    if unknown:
        raise KeyError(f"ur5_allegro action has unknown key(s) {unknown}; expected exactly {list(ACTION_KEYS)}")
    values = []
    for key in ACTION_KEYS:
        value = action[key]
        array = np.asarray(value.detach().cpu() if hasattr(value, "detach") else value)
        if isinstance(value, bool) or array.dtype == bool or array.dtype.kind not in "fiu" or array.size != 1:
            raise TypeError(f"ur5_allegro action[{key!r}] must be one number, got {value!r}")
        values.append(float(array.reshape(())))
    return np.array(values)


def make_backend(config: UR5AllegroConfig, kinematics: Ur5AllegroKinematics, calibration: dict) -> Ur5AllegroBackend:
    """The backend the config asks for (`auto`: hardware when configured, else sim)."""
    backend = config.resolved_backend
    if backend == "sim":
        from lerobot_dexskills.robots.ur5_allegro.sim_backend import MujocoBackend

        return MujocoBackend(config.fps)
    from lerobot_dexskills.robots.ur5_allegro.hardware.backend import make_hardware_backend
    from lerobot_dexskills.robots.ur5_allegro.hardware.tactile_sources import TactileCalibration

    tactile = TactileCalibration.from_json(calibration["tactile"]) if "tactile" in calibration else TactileCalibration()
    return make_hardware_backend(config, kinematics.lower[N_ARM:], kinematics.upper[N_ARM:], tactile)


class UR5Allegro(Robot):
    """UR5 arm with an Allegro hand and four tactile fingertips (see module docstring)."""

    config_class = UR5AllegroConfig
    name = "ur5_allegro"

    def __init__(self, config: UR5AllegroConfig):
        super().__init__(config)
        self.config = config
        self.kinematics = Ur5AllegroKinematics()
        self.backend = make_backend(config, self.kinematics, self.calibration)
        self.tactile = TactileFilter(config.fps, config.tactile_cutoff_hz, config.tactile_saturation_n,
                                     config.contact_threshold_n)  # fmt: skip
        self._ws_min, self._ws_max = np.array(config.workspace_min), np.array(config.workspace_max)
        self._q_target: np.ndarray | None = None
        # What the last `get_observation` returned: a teleoperator acting on the robot's state
        # reads it instead of observing again (which would step the stateful tactile filter twice).
        self.last_observation: dict[str, float] | None = None
        self.cameras = make_cameras_from_configs(config.cameras)  # LeRobot's record() reads `robot.cameras`

    @cached_property
    def observation_features(self) -> dict[str, type]:
        cameras = {name: (c.height, c.width, 3) for name, c in self.config.cameras.items()}
        return dict.fromkeys(OBSERVATION_KEYS, float) | cameras

    @cached_property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_KEYS, float)

    @property
    def is_connected(self) -> bool:
        return self.backend.is_connected

    @property
    def is_calibrated(self) -> bool:
        """The UR5 and Allegro report calibrated joint angles; the real fingertips need
        zero offsets (the simulator's forces need none)."""
        return self.backend.name == "sim" or "tactile" in self.calibration

    def calibrate(self) -> None:
        """Hardware: re-zero the tactile fingertips (nothing may touch them) and save the
        offsets to `calibration_dir/{id}.json`. Asks for confirmation only on a terminal."""
        if self.backend.name == "sim":
            return
        self._require_connected()
        if sys.stdin.isatty():
            input(f"{self}: zeroing the tactile fingertips. Make sure nothing touches them, then press ENTER ")
        else:
            logger.warning("%s: zeroing the tactile fingertips now (no terminal to confirm): nothing may touch them",
                           self)  # fmt: skip
        self.backend.zero_tactile()
        self.calibration = {"tactile": self.backend.calibration.to_json()}
        self._save_calibration()
        logger.info("%s: tactile calibration saved to %s", self, self.calibration_fpath)

    def _load_calibration(self, fpath: Path | None = None) -> None:
        """The calibration file holds the tactile calibration (`{"tactile": {...}}`), not motor ranges."""
        self.calibration = json.loads(Path(fpath or self.calibration_fpath).read_text())

    def _save_calibration(self, fpath: Path | None = None) -> None:
        Path(fpath or self.calibration_fpath).write_text(json.dumps(self.calibration, indent=2))

    def configure(self) -> None:
        """Nothing to configure beyond the config: gains live in the backend."""

    def connect(self, calibrate: bool = True, discoverable: bool = True) -> None:
        """`discoverable`: listed by `connected_robots()`, where an in-process teleoperator finds the
        robot `lerobot-record` built; an env's private robot is not, so it is never driven by one."""
        if self.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        if self.config.backend == "auto" and self.backend.name == "sim":
            logger.info("%s: no hardware configured (ur5_host unset), using the MuJoCo simulator", self)
        elif self.config.backend == "auto":
            logger.info("%s: ur5_host is set, using the hardware (UR5 at %s)", self, self.config.ur5_host)
        self.backend.connect()
        for cam in self.cameras.values():
            cam.connect()
        if not self.is_calibrated:
            if calibrate:
                self.calibrate()
            else:
                logger.warning("%s: no tactile calibration at %s; fingertip forces are not zeroed", self,
                               self.calibration_fpath)  # fmt: skip
        self.sync_targets()
        if discoverable:
            _CONNECTED.add(self)
        logger.info("%s connected (backend: %s)", self, self.backend.name)

    def sync_targets(self) -> None:
        """Make the held target the measured pose (after connecting or a simulator reset)."""
        self._require_connected()
        self._q_target = self.backend.read().q
        self.tactile.reset()

    def control_state(self) -> tuple:
        """What the robot carries from one step to the next besides its devices' state (the
        held target, the tactile filter, the last observation), for `restore_control_state`."""
        return self._q_target.copy(), self.tactile.filtered_n.copy(), self.last_observation

    def restore_control_state(self, state: tuple) -> None:
        q_target, filtered_n, self.last_observation = state
        self._q_target, self.tactile.filtered_n[:] = q_target.copy(), filtered_n

    def _require_connected(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected: call `connect()` first")

    def get_observation(self) -> dict[str, float]:
        self._require_connected()
        reading = self.backend.read()
        k = self.kinematics.state(reading.q)
        vel, angvel = self.kinematics.ee_twist(reading.q, reading.dq)
        tactile_norm, contact = self.tactile.update(reading.fingertip_force)
        values = np.concatenate([
            k.ee_pos, k.ee_rotvec, vel, angvel, reading.q[N_ARM:],
            np.hstack([k.fingertip_pos, k.fingertip_quat]).ravel(), reading.fingertip_force.ravel(),
            tactile_norm, contact,
        ])  # fmt: skip
        frames = {name: cam.async_read() for name, cam in self.cameras.items()}
        self.last_observation = dict(zip(OBSERVATION_KEYS, values.tolist(), strict=True)) | frames
        return self.last_observation

    def send_action(self, action: dict[str, float]) -> dict[str, float]:
        self._require_connected()
        delta = self._safe_increment(_action_vector(action))
        q_target = self._apply(delta)
        self.backend.command(q_target)
        return dict(zip(ACTION_KEYS, delta.tolist(), strict=True))

    def safe_action(self, action: dict[str, float]) -> dict[str, float]:
        """The increment `send_action(action)` would apply now (capped, force-limited), without
        sending it: what a recording labels a step with when it executes another action."""
        self._require_connected()
        delta = self._safe_increment(_action_vector(action))
        return dict(zip(ACTION_KEYS, delta.tolist(), strict=True))

    def _safe_increment(self, delta: np.ndarray) -> np.ndarray:
        """Refuse non-finite actions, cap each increment, respect the fingertip-force limit."""
        c = self.config
        if not np.all(np.isfinite(delta)):
            logger.warning("%s: refused a non-finite action %s; holding the current target", self, delta)
            return np.zeros_like(delta)
        parts = [(delta[0:3], c.max_ee_step_m, "ee translation"), (delta[3:6], c.max_ee_step_rad, "ee rotation")]
        parts += [(delta[6 + 3 * i : 9 + 3 * i], c.max_fingertip_step_m, f"{f} translation")
                  for i, f in enumerate(FINGERS)]  # fmt: skip
        for part, cap, what in parts:
            peak = float(np.abs(part).max())  # scaled first: the norm of a 1e200 step must not overflow to inf
            norm = peak * float(np.linalg.norm(part / peak)) if peak > 0 else 0.0
            if norm > cap * (1 + 1e-9):  # a step scaled to the cap is not over it
                logger.warning("%s: %s increment %.4f capped to %.4f", self, what, norm, cap)
                part *= cap / norm  # views into `delta`
        reading = self.backend.read()
        frames = self.kinematics.state(reading.q)
        # Forces on the fingertips in the base frame; they point out of what they touch,
        # so moving against one pushes further in.
        tip_rot = Rotation.from_quat(frames.fingertip_quat).as_matrix()
        world_forces = np.einsum("kij,kj->ki", tip_rot, reading.fingertip_force)
        self._limit_push(delta[0:3], world_forces.sum(axis=0))
        for i in np.flatnonzero(self.tactile.filtered_n > c.max_fingertip_force_n):
            magnitude = np.linalg.norm(world_forces[i])
            if magnitude == 0:
                continue
            normal = frames.palm_rot.T @ (world_forces[i] / magnitude)
            step = delta[6 + 3 * i : 9 + 3 * i]
            into = min(float(step @ normal), 0.0)
            if into < 0:
                logger.warning("%s: %s above the %.1f N force limit, not pushing further in", self, FINGERS[i],
                               c.max_fingertip_force_n)  # fmt: skip
                step -= into * normal
        return delta

    def _limit_push(self, ee_step: np.ndarray, net_force: np.ndarray) -> None:
        """The arm's force limit, in place on the flange translation `ee_step` (3,). Above
        `push_onset_n` of net fingertip force, the step's part against the force (pushing
        further in) is held to `push_compliance_m_per_n` x (`max_push_force_n` - force): an
        admittance law that slows the approach as the force builds, stops it at the limit
        and backs off above it, so the force settles at the limit. Below the onset (light
        touches, a held object's weight) steps pass unchanged."""
        c = self.config
        magnitude = float(np.linalg.norm(net_force))
        if magnitude <= c.push_onset_n:
            return
        normal = net_force / magnitude  # out of what the hand pushes on
        into = -float(ee_step @ normal)  # the step's speed into the contact (m per step)
        allowed = max(c.push_compliance_m_per_n * (c.max_push_force_n - magnitude), -c.max_ee_step_m)
        if into > allowed:
            ee_step += (into - allowed) * normal
            logger.debug("%s: %.1f N pushed through the fingertips (limit %.1f N): flange step into the "
                         "contact held to %.1f mm", self, magnitude, c.max_push_force_n, 1e3 * allowed)  # fmt: skip

    def _apply(self, delta: np.ndarray) -> np.ndarray:
        """Integrate the increments on the held target, clip to the workspace, solve the IK."""
        k = self.kinematics.state(self._q_target)
        ee_pos = np.clip(k.ee_pos + delta[0:3], self._ws_min, self._ws_max)
        if not np.allclose(ee_pos, k.ee_pos + delta[0:3]):
            logger.warning("%s: end-effector target clipped to the workspace %s..%s", self, self._ws_min,
                           self._ws_max)  # fmt: skip
            delta[0:3] = ee_pos - k.ee_pos
        ee_rot = Rotation.from_rotvec(delta[3:6]).as_matrix() @ k.ee_rot
        tips = k.tips_in_palm + delta[6:].reshape(4, 3)
        q = self.kinematics.solve(self._q_target, ee_pos, ee_rot, tips)  # within joint limits
        cap = np.r_[np.full(N_ARM, self.config.max_arm_joint_step_rad), np.full(len(q) - N_ARM, self.config.max_hand_joint_step_rad)]
        step = q - self._q_target
        if np.any(np.abs(step) > cap):
            logger.warning("%s: joint step %.3f rad over the per-step cap (IK jump); capped", self, float(np.abs(step).max()))
            q = self._q_target + np.clip(step, -cap, cap)
        self._q_target = q
        return self._q_target

    def disconnect(self) -> None:
        self._require_connected()
        _CONNECTED.discard(self)
        self.backend.disconnect()
        for cam in self.cameras.values():
            cam.disconnect()
        self._q_target = None
        logger.info("%s disconnected", self)
