"""Grasp geometry and scripted reference controllers for the `dexskills_sim` tasks.

The hand grasps palm down: flange horizontal, fingers pointing along +x (away from the
robot), palm facing the table. In the palm frame, fingers flex towards +x (down in the
world) and the thumb opposes them along the palm z axis (world x). Tasks lay objects with
their long side facing the robot, so the hand closes across the narrow side (7.5 cm for
the package, 8.5 cm for the sponge) with the three fingers spread along the length, as a
real Allegro grasp does. The object centre sits at `GRASP_POINT` (palm frame). The
bottle standing on the table is grasped from the side instead (`SIDE_GRASP`), its mouth
free above the hand. Tasks use this geometry for their starting conditions; the
controllers use it to act, only through the robot's 18-d action and the observation
(the release state and the object pose), never through the simulator. Each controller is
the expert its task is held to (it must succeed, doing nothing must fail);
`envs.modeling_scripted_grasp` wraps `GraspController` as a LeRobot policy for
`lerobot-eval`.
"""

from __future__ import annotations

import abc

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.layout import STATE_CONTACT, STATE_EE_POS
from lerobot_dexskills.sim.robot_description import PALM_OFFSET

# Flange orientation of the palm-down grasp: columns are the palm x, y, z axes in the world.
PALM_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# Side grasp of the upright bottle: palm facing +x, fingers along +y spread down its
# height, thumb opposing them across its width, the mouth above the hand and free.
SIDE_GRASP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# Fingers pointing down, for touching and wiping from above: the palm-down grasp turned 90
# deg about y (palm x towards the robot, palm y as in the grasp), so that a chain turns the
# wrist by a quarter turn between touching and grasping (`envs.reorient`).
FINGERS_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
# Object centre in the palm frame at grasp (m): 7.2 cm below the palm, so every finger
# link clears the top of a 4.5 cm tall object by 7 mm, and centred between the preshape's
# fingertips and thumb tip along the palm z axis.
GRASP_POINT = np.array([0.072, 0.0, 0.030])
# The bottle (7 cm wide) sits further out: its side clears the preshape's finger links.
BOTTLE_GRASP_POINT = np.array([0.085, 0.0, 0.030])
PREGRASP_LIFT = 0.05  # the pre-grasp flange pose is this far above the grasp pose (m)
SIDE_APPROACH = np.array([-0.06, 0.0, 0.0])  # side pre-grasp: the hand this far back from the grasp (m)
# Hand joint preshape (16,), optimised on the URDF's collision boxes: fingers hooked
# (fingertips 7.2 cm below the palm, 9.7 cm out along it), thumb tip level with them at
# -3.3 cm, its joints kept 0.2 rad inside their limits so it can still close: a 13.1 cm
# opening between tip centres, about 1.5 cm clearance each side of a 7.5 cm object.
PRESHAPE = np.array([-0.057, 0.294, 0.602, 0.487, 0.0, 0.294, 0.602, 0.487, 0.057, 0.294, 0.602, 0.487,
                     1.396, 0.963, 0.544, 1.519])  # fmt: skip
# Wipe hand: straight fingers pointing down, thumb folded under the palm out of the way.
WIPE_HAND = np.zeros(16)
WIPE_HAND[12] = 1.39
WIPE_REACH = 0.133 + 0.012  # straight fingers: palm to the bottom of the fingertip spheres (m)
CLOSE_STEP = 0.005  # fingertip travel per step towards the object until it touches (m)
SQUEEZE_STEP = 0.003  # fingertip travel per step into the object once all four touch (m)
SQUEEZE_STEPS = 4  # squeezing steps: sets the grip force the position-controlled hand holds
LIFT_STEP = 0.01  # flange rise per step while lifting (m)
LIFT_HEIGHT = 0.15  # the expert lifts this far above the grasp, then holds (m)
WIPE_STEP = 0.005  # flange travel per step along +x while wiping (m)
WIPE_PRESS = 0.002  # flange descent per step while pressing: the robot's push-force limit stops it
WIPE_CONTACTS = 3  # fingertips (of the 3 fingers; the thumb is folded away) that must touch
WIPE_PRESS_STEPS = 6  # pressing steps once they touch, before wiping
WIPE_TRAVEL = 0.12  # flange travel along +x of one wipe (m)
# Before touching, the flange centres over the object this far behind its middle (m): the
# fingertips slip ~4 cm over the sponge during a wipe, and at its leading edge they tip it.
WIPE_SETBACK = 0.01
DRIFT_M = 0.003  # per-step scale of the smooth drift on free-space moves (m)
# A palm-down grasp turns the wrist about the vertical to square the hand to an object lying
# askew by more than this (rad): every task places its objects within it, a flipped sponge lands
# up to ~13 deg off, where the open hand (10.7 cm between fingertip pads) no longer clears it.
ALIGN_DEADBAND = np.deg2rad(4.0)
ALIGN_STEP = 0.08  # wrist turn per step while squaring the grasp (rad)


def grasp_yaw(object_rot: np.ndarray) -> float:
    """The wrist turn about the vertical (rad) that squares a palm-down grasp to a flat object
    (its y axis, across its narrow side, along the hand's closing axis, world x), less
    `ALIGN_DEADBAND`; 0 for an object not lying flat."""
    across = object_rot[:, 1]
    if abs(across[2]) > 0.5:
        return 0.0
    yaw = (np.arctan2(across[1], across[0]) + np.pi / 2) % np.pi - np.pi / 2
    return float(np.sign(yaw) * max(abs(yaw) - ALIGN_DEADBAND, 0.0))


def grasp_flange_pos(
    object_pos: np.ndarray, rot: np.ndarray = PALM_DOWN, point: np.ndarray = GRASP_POINT
) -> np.ndarray:
    """Flange position that puts `object_pos` at `point` (palm frame) of the hand with
    flange orientation `rot`: by default the palm-down grasp."""
    palm = object_pos - rot @ point
    return palm - rot[:, 2] * PALM_OFFSET


def pregrasp_flange_pos(object_pos: np.ndarray) -> np.ndarray:
    """The palm-down pre-grasp pose `reach` ends at: the grasp pose, `PREGRASP_LIFT` higher."""
    return grasp_flange_pos(object_pos) + np.array([0.0, 0.0, PREGRASP_LIFT])


class ScriptedController(abc.ABC):
    """A phase machine acting on the env's observation: `agent_pos` (27) and
    `environment_state` (the task object's position and (x, y, z, w) quaternion)."""

    first_phase: str

    def __init__(self, max_ee_step_m: float = 0.02, rng: np.random.Generator | None = None):
        self.rng = rng
        # The flange orientation its chain has commanded (`envs.sim_skill.ChainExpert` sets it
        # before each act; None outside a chain): the state does not observe it.
        self.flange_rot: np.ndarray | None = None
        self.max_step = max_ee_step_m * (rng.uniform(0.7, 1.0) if rng is not None else 1.0)
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self.phase = self.first_phase
        self.drift = np.zeros(3)

    def _toward(self, ee_pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Half the remaining distance, capped: the arm lags its target by about a step."""
        step = 0.5 * (goal - ee_pos)
        norm = np.linalg.norm(step)
        return step if norm <= self.max_step else step * (self.max_step / norm)

    def _move(self, action: np.ndarray, ee_pos: np.ndarray, goal: np.ndarray, tol: float, then: str) -> None:
        """Write the flange step towards `goal` (with the drift of a human hand, which the
        next steps correct); go to phase `then` once within `tol` (m)."""
        if self.rng is not None:
            self.drift = 0.8 * self.drift + 0.2 * self.rng.normal(0.0, DRIFT_M, 3)
        action[:3] = self._toward(ee_pos, goal) + self.drift
        if np.linalg.norm(goal - ee_pos) < tol:
            self.phase = then

    def act(self, state: np.ndarray, object_pose: np.ndarray) -> np.ndarray:
        """The 18-d action (ΔEE 6, ΔFingertip 4x3 in the palm frame) for one step."""
        action = np.zeros(18)
        contact = state[STATE_CONTACT] > 0.5
        self._act(action, state[STATE_EE_POS], contact, np.asarray(object_pose, dtype=float))
        return action

    @abc.abstractmethod
    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        """Fill `action` (zeros: hold still) for the current phase."""


class GraspController(ScriptedController):
    """`reach` / `pre_grasp` / `grasp` (palm down, from above) and the bottle's side grasp
    (`SideGraspController`): reach the pre-grasp pose, approach the grasp pose, close each
    fingertip until it touches, squeeze a fixed depth, lift `LIFT_HEIGHT` with that grip
    (finger targets fixed), then hold."""

    first_phase = "reach"
    rot, point, approach = PALM_DOWN, GRASP_POINT, np.array([0.0, 0.0, PREGRASP_LIFT])
    aligns = True  # squares the hand to the object while reaching (`grasp_yaw`); the bottle's grasps do not

    def __init__(self, max_ee_step_m: float = 0.02, rng: np.random.Generator | None = None, stop_at: str | None = None):
        self.stop_at = stop_at  # a phase to hold in instead (`reach` stops at "approach", `pre_grasp` at "close")
        super().__init__(max_ee_step_m, rng)

    def reset(self) -> None:
        super().reset()
        self.squeeze = 0
        self.lift_top = 0.0
        self.hand: np.ndarray | None = None  # the grasp's flange orientation, fixed as it starts

    def hand_rot(self, object_rot: np.ndarray) -> np.ndarray:
        """The flange orientation of this grasp of an object at `object_rot`."""
        yaw = grasp_yaw(object_rot) if self.aligns else 0.0
        return Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix() @ self.rot

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.hand is None:  # outside a chain the wrist's orientation is unknown: it is not turned
            turns = self.aligns and self.flange_rot is not None
            self.hand = self.hand_rot(Rotation.from_quat(pose[3:7]).as_matrix()) if turns else self.rot
        grasp = grasp_flange_pos(pose[:3], self.hand, self.point)
        if self.phase == self.stop_at:
            return
        if self.phase == "reach":
            self._move(action, ee_pos, grasp + self.approach, 0.01, then="approach")
            if self.aligns and self.flange_rot is not None:  # square the wrist to the grasp on the way
                turn = Rotation.from_matrix(self.hand @ self.flange_rot.T).as_rotvec()
                action[3:6] = turn * min(1.0, ALIGN_STEP / max(np.linalg.norm(turn), 1e-9))
        elif self.phase == "approach":
            self._move(action, ee_pos, grasp, 0.006, then="close")
        elif self.phase == "close":
            # Fingers (palm +z side) close towards -z, the thumb (index 3) towards +z.
            squeezing = contact.all()
            step = SQUEEZE_STEP if squeezing else CLOSE_STEP
            for i in range(4):
                if squeezing or not contact[i]:
                    action[6 + 3 * i + 2] = step if i == 3 else -step
            self.squeeze += int(squeezing)
            if self.squeeze >= SQUEEZE_STEPS:
                self.phase, self.lift_top = "lift", ee_pos[2] + LIFT_HEIGHT
        elif self.phase == "lift":
            action[2] = min(LIFT_STEP, max(self.lift_top - ee_pos[2], 0.0))
            if ee_pos[2] >= self.lift_top - 0.005:
                self.phase = "hold"


class SideGraspController(GraspController):
    """The bottle standing on the table: the same grasp from the side, approached along +x."""

    rot, point, approach, aligns = SIDE_GRASP, BOTTLE_GRASP_POINT, SIDE_APPROACH, False


class LyingBottleGraspController(GraspController):
    """The bottle lying on its side (before a flip stands it up): palm down from above across
    its width, as the others are grasped, its centre as far out as in the side grasp (lying,
    it is 7 cm tall, so the finger links clear its top)."""

    point, aligns = BOTTLE_GRASP_POINT, False


class WipeController(ScriptedController):
    """`wipe_forth` / `wipe_back`: from the fingertips above the sponge, press down (centring
    over it until the first touch, `WIPE_SETBACK`) until most fingertips touch and
    `WIPE_PRESS_STEPS` more (the robot's push-force limit stops the descent at its set
    force), then push the sponge along x (`direction` +1 forth, -1 back)
    on the table by `WIPE_TRAVEL`, still pressing, so it wipes the table under the hand;
    then hold."""

    first_phase = "press"

    def __init__(self, rng: np.random.Generator | None = None, direction: float = 1.0):
        self.direction = direction
        super().__init__(rng=rng)

    def reset(self) -> None:
        super().reset()
        self.pressed = 0
        self.wipe_end = 0.0

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.phase == "hold":
            return
        action[2] = -WIPE_PRESS
        if self.phase == "press" and not contact.any():  # centre over it while descending, a little behind
            goal = pose[:3] - self.direction * np.array([WIPE_SETBACK, 0.0, 0.0])
            action[:2] = self._toward(ee_pos, goal)[:2]
        self.pressed += int(contact.sum() >= WIPE_CONTACTS)
        if self.phase == "press" and self.pressed > WIPE_PRESS_STEPS:
            self.phase, self.wipe_end = "wipe", ee_pos[0] + self.direction * WIPE_TRAVEL
        if self.phase == "wipe":
            action[0] = self.direction * WIPE_STEP
            if self.direction * (ee_pos[0] - self.wipe_end) >= 0:
                self.phase = "hold"
