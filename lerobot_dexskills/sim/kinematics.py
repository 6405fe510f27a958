"""Pinocchio kinematics of the UR5 + Allegro: poses, velocities and inverse kinematics.

Backend-agnostic on purpose: a hardware backend only measures joint angles and forces,
so the robot derives the end-effector pose and velocity and the fingertip poses from
them with this model, in simulation and on hardware alike. The model is built from the
same URDF as the MuJoCo scene (`robot_description`).

IK is damped least squares, solved in two decoupled parts because the action is: the
arm (6 joints) tracks the flange pose; each finger (4 joints) tracks its fingertip
position in the palm frame, which depends on that finger's joints only.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from lerobot_dexskills.sim.robot_description import (
    ARM_JOINTS,
    EE_LINK,
    FINGERTIP_LINKS,
    HAND_JOINTS,
    PALM_LINK,
    ur5_allegro_urdf,
)

N_ARM, N_HAND = len(ARM_JOINTS), len(HAND_JOINTS)
NQ = N_ARM + N_HAND
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclasses.dataclass
class KinematicState:
    """Frames of one configuration, all in the robot base (world) frame."""

    ee_pos: np.ndarray  # (3,) flange position (m)
    ee_rot: np.ndarray  # (3, 3) flange orientation
    palm_pos: np.ndarray  # (3,)
    palm_rot: np.ndarray  # (3, 3)
    fingertip_pos: np.ndarray  # (4, 3)
    fingertip_quat: np.ndarray  # (4, 4) unit quaternions, (x, y, z, w) as in the release

    @property
    def ee_rotvec(self) -> np.ndarray:
        """Flange orientation (3,) as a rotation vector, angle in [0, pi]."""
        return pin.log3(self.ee_rot)

    @property
    def tips_in_palm(self) -> np.ndarray:
        """Fingertip positions (4, 3) in the palm frame: the frame of fingertip actions."""
        return (self.fingertip_pos - self.palm_pos) @ self.palm_rot


@dataclasses.dataclass(frozen=True)
class IKParams:
    """Damped-least-squares settings; the defaults converge in 2-3 iterations at 20 Hz steps."""

    iterations: int = 4  # Gauss-Newton iterations per solve
    damping: float = 1e-3  # Levenberg damping (squared singular-value floor)
    rot_weight: float = 0.3  # m per rad: weight of orientation against position error
    tol: float = 1e-4  # stop when every residual is below this (m / weighted rad)


# IK seeds for poses far from the current one: the elbow-up arm facing ahead or to the
# right, with each of the UR5's wrist branches (wrist 1 in 4 quarter turns, wrist 2 at
# +-90 deg).
ARM_SEEDS: tuple[tuple[float, ...], ...] = tuple(
    (pan, -np.pi / 2, np.pi / 2, w1, w2, 0.0)
    for pan in (0.0, -1.0) for w1 in (-np.pi / 2, 0.0, np.pi / 2, -np.pi) for w2 in (-np.pi / 2, np.pi / 2)
)  # fmt: skip
CLEARANCE_LINKS = ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")


class Ur5AllegroKinematics:
    """Pinocchio model of the robot, joint vector ordered `ARM_JOINTS + HAND_JOINTS`."""

    def __init__(self, ik: IKParams | None = None):
        self.model = pin.buildModelFromXML(ur5_allegro_urdf())
        self.data = self.model.createData()
        self.ik = ik or IKParams()
        # Pinocchio orders joints depth first (thumb before middle finger): map to ours.
        self._qi = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in (*ARM_JOINTS, *HAND_JOINTS)])
        if self.model.nq != NQ or sorted(self._qi) != list(range(NQ)):
            raise RuntimeError(f"the URDF does not have the expected {NQ} revolute joints: {list(self.model.names)}")
        self.lower = self.model.lowerPositionLimit[self._qi]
        self.upper = self.model.upperPositionLimit[self._qi]
        self._ee = self.model.getFrameId(EE_LINK)
        self._palm = self.model.getFrameId(PALM_LINK)
        self._tips = [self.model.getFrameId(name) for name in FINGERTIP_LINKS]
        # Pinocchio's Jacobian columns of the arm's joints and of each finger's 4, in our order
        self._arm_columns = self._qi[:N_ARM]
        self._finger_columns = [self._qi[N_ARM + 4 * i : N_ARM + 4 * i + 4] for i in range(len(FINGERTIP_LINKS))]

    def _pin(self, q: np.ndarray) -> np.ndarray:
        """Our joint order -> Pinocchio's."""
        out = np.empty(NQ)
        out[self._qi] = q
        return out

    def _forward(self, q: np.ndarray) -> None:
        pin.framesForwardKinematics(self.model, self.data, self._pin(q))

    def state(self, q: np.ndarray) -> KinematicState:
        """Frames at joint angles `q` (22,)."""
        self._forward(q)
        frames = self.data.oMf
        tips = [frames[i] for i in self._tips]
        quats = np.array([pin.Quaternion(t.rotation).coeffs() for t in tips])  # (x, y, z, w)
        return KinematicState(
            ee_pos=frames[self._ee].translation.copy(),
            ee_rot=frames[self._ee].rotation.copy(),
            palm_pos=frames[self._palm].translation.copy(),
            palm_rot=frames[self._palm].rotation.copy(),
            fingertip_pos=np.array([t.translation for t in tips]),
            fingertip_quat=quats,
        )

    def ee_twist(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flange linear (m/s) and angular (rad/s) velocity in the base frame."""
        pin.forwardKinematics(self.model, self.data, self._pin(q), self._pin(dq))
        pin.updateFramePlacements(self.model, self.data)
        v = pin.getFrameVelocity(self.model, self.data, self._ee, _LWA)
        return v.linear.copy(), v.angular.copy()

    def solve(
        self, q: np.ndarray, ee_pos: np.ndarray, ee_rot: np.ndarray, tips_in_palm: np.ndarray
    ) -> np.ndarray:
        """Joint targets (22,) within the joint limits that best reach the flange pose
        (`ee_pos`, `ee_rot`) and the palm-frame fingertip positions (4, 3), from `q`."""
        p, frames = self.ik, self.data.oMf
        q = np.clip(np.asarray(q, dtype=float).copy(), self.lower, self.upper)
        weights = np.array([1, 1, 1, p.rot_weight, p.rot_weight, p.rot_weight])
        ee_pos, ee_rot = np.asarray(ee_pos, dtype=float), np.asarray(ee_rot, dtype=float)
        for _ in range(p.iterations):
            pin.computeJointJacobians(self.model, self.data, self._pin(q))  # placements too
            pin.updateFramePlacements(self.model, self.data)
            current, palm = frames[self._ee], frames[self._palm]
            palm_rot = palm.rotation
            err = np.concatenate([ee_pos - current.translation, pin.log3(ee_rot @ current.rotation.T)]) * weights
            tips = np.array([frames[frame].translation for frame in self._tips])
            tip_err = tips_in_palm - (tips - palm.translation) @ palm_rot
            if max(np.abs(err).max(), np.abs(tip_err).max()) < p.tol:
                break
            arm_jac = pin.getFrameJacobian(self.model, self.data, self._ee, _LWA)[:, self._arm_columns]
            q[:N_ARM] += _dls(arm_jac * weights[:, None], err, p.damping)
            tip_jac = np.stack([palm_rot.T @ pin.getFrameJacobian(self.model, self.data, frame, _LWA)[:3, columns]
                                for frame, columns in zip(self._tips, self._finger_columns, strict=True)])  # fmt: skip
            q[N_ARM:] += _dls(tip_jac, tip_err, p.damping).ravel()  # each finger on its own
            q = np.clip(q, self.lower, self.upper)
        return q

    def solve_from_afar(self, hand_q: np.ndarray, ee_pos: np.ndarray, ee_rot: np.ndarray) -> np.ndarray:
        """Joint angles (22,) with the flange at (`ee_pos`, `ee_rot`) and the hand at `hand_q`
        (16,), whatever the current pose: the local IK runs from every `ARM_SEEDS` branch and
        the solution reaching the pose whose wrist and forearm stand highest wins (the local
        IK alone may pick a branch that puts the wrist through the table). Deterministic."""
        best, best_score = None, -np.inf
        for seed in ARM_SEEDS:
            q = np.concatenate([seed, hand_q])
            tips = self.state(q).tips_in_palm
            for _ in range(10):
                q = self.solve(q, ee_pos, ee_rot, tips)
            k = self.state(q)
            reached = np.linalg.norm(k.ee_pos - ee_pos) < 1e-3 and np.linalg.norm(pin.log3(k.ee_rot @ ee_rot.T)) < 1e-2
            lowest = min(self.data.oMf[self.model.getFrameId(n)].translation[2] for n in CLEARANCE_LINKS)
            score = lowest if reached else lowest - 10.0
            if score > best_score:
                best, best_score = q, score
        return best


def _dls(jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares step J^T (J J^T + λ I)^-1 e, batched over leading axes."""
    jac_t = np.swapaxes(jac, -1, -2)
    return (jac_t @ np.linalg.solve(jac @ jac_t + damping * np.eye(jac.shape[-2]), err[..., None]))[..., 0]
