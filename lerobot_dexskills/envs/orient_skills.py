"""The orientation skills: twist (roll the held object with the wrist), vertical_place (set
it down standing on its end), flip (turn it over), pre_rotate and rotate (turn it in place on
the table).

Twist rolls the wrist about the flange's own axis (the UR5's last joint), along which
fingers and thumb oppose: the bottle in its side grasp tips its mouth towards +x (away
from the robot), an object held palm down rolls so that its long side stands up. Vertical Place turns the object's long axis
upright (the bottle's mouth up), as measured on the object, then lowers it onto the table.
Flip grasps the object from above, stands it on its end as Vertical Place does and lets go:
that stands the lying bottle up; the sponge is then toppled face down from behind. Rotate
grasps the object where it stands and turns the hand about the vertical through it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.envs.grasp_skills import OPEN_STEPS, PreGrasp, grasp_controller, open_fingers
from lerobot_dexskills.envs.sim_skill import AT_REST, SimSkill, register
from lerobot_dexskills.sim.scene import BOTTLE, OBJECTS, PACKAGE, POUR_TARGET, SPONGE, TABLE_TOP

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

TWIST_GOAL = np.deg2rad(90.0)  # the roll a twist needs
TWIST_ANGLE = np.deg2rad(100.0)  # the roll the expert makes
TWIST_STEP = 0.08  # wrist roll per step (rad)
TWIST_CLEARANCE = 0.08  # a twist lifts an object resting on the table this far first (m): the roll swings it down
UPRIGHT_TOL = np.deg2rad(10.0)  # vertical_place: the long axis this close to vertical
PLACE_GAP = 0.002  # the expert lowers the object's bottom to this height above the table (m)
# An object held this close to the bowl's axis (m), as task P's pour leaves the package, is
# first carried level to `BOWL_CLEARANCE` from it, away from the bowl, before it is set down
# (carried to 18 cm, the palm beside the upright package came down on the bowl's wall).
BOWL_NEAR, BOWL_CLEARANCE = 0.2, 0.25
ROTATE_GOAL, ROTATE_ANGLE = np.deg2rad(45.0), np.deg2rad(55.0)  # the yaw a rotate needs, and the expert's turn
FLIP_BACK_OFF = 0.06  # after a flip the open hand backs away from the bottle this far, level (m)
FLIP_CLEAR = 0.19  # ... so that the flange ends this far from its axis (m; 0.15-0.16 when the hand opens)
# Toppling the sponge stood on its end: the flange rises this far over its top, comes down past
# it with the back of the hand this far from its face (the hand's half thickness included), to
# this far below its top, and pushes this far (m).
TOPPLE_CLEAR, TOPPLE_STANDOFF, TOPPLE_DEPTH, TOPPLE_PUSH = 0.09, 0.04, 0.03, 0.08
TOPPLE_SHIFT = 0.06  # ... with the hand this far out along the fingers: the palm's back pushes its middle, not an edge


def twist_axis(obj: str, flange_rot: np.ndarray | None) -> np.ndarray:
    """The world axis of the wrist roll: the flange's own axis (along which fingers and
    thumb oppose), signed so that the bottle's mouth tips towards +x; outside a chain (no
    flange orientation known), that of the untouched grasp of `obj`."""
    preferred = np.array([0.0, 1.0, 0.0]) if obj == BOTTLE.name else np.array([1.0, 0.0, 0.0])
    if flange_rot is None:
        return preferred
    axis = flange_rot[:, 2]
    return axis if axis @ preferred >= 0 else -axis


def long_axis(obj: str) -> tuple[int, float]:
    """The object axis that stands up when it is placed vertically (the bottle: its z, mouth
    up) and the object's half length along it (m)."""
    size = next(o for o in OBJECTS if o.name == obj).size
    return int(np.argmax(size)), max(size) / 2


def upright_error(obj: str, rot: np.ndarray, end: float | None = None) -> np.ndarray:
    """Rotation vector (world) that turns the long axis of `obj`, at orientation `rot`, to
    vertical with its `end` (+1 or -1 along it) up; by default the bottle's mouth, for the
    others whichever end is nearer."""
    axis = rot[:, long_axis(obj)[0]]
    if end is not None:
        axis = end * axis
    elif obj != BOTTLE.name and axis[2] < 0:
        axis = -axis
    cross = np.cross(axis, [0.0, 0.0, 1.0])
    angle = np.arctan2(np.linalg.norm(cross), axis[2])
    return cross / max(np.linalg.norm(cross), 1e-9) * angle


class TwistController(scripted.ScriptedController):
    """`twist`: roll the wrist `TWIST_ANGLE` about `axis`, the grip unchanged, then hold; an
    object still resting on the table is first lifted `TWIST_CLEARANCE` clear of it."""

    first_phase = "clear"

    def __init__(self, rng: np.random.Generator | None = None, obj: str = BOTTLE.name):
        self.obj, self.half_height = obj, next(o for o in OBJECTS if o.name == obj).size[2] / 2
        super().__init__(rng=rng)

    def reset(self) -> None:
        super().reset()
        self.rolled, self.top, self.axis = 0.0, None, None

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.axis is None:  # the flange axis as the twist begins: the roll is about it
            self.axis = twist_axis(self.obj, self.flange_rot)
        if self.phase == "clear":
            if self.top is None:
                low = pose[2] - self.half_height - TABLE_TOP < TWIST_CLEARANCE
                self.top = ee_pos[2] + (TWIST_CLEARANCE if low else 0.0)
            action[2] = min(scripted.LIFT_STEP, max(self.top - ee_pos[2], 0.0))
            if self.top - ee_pos[2] < 0.005:
                self.phase = "roll"
        if self.phase == "roll":
            step = min(TWIST_STEP, TWIST_ANGLE - self.rolled)
            action[3:6] = step * self.axis
            self.rolled += step
            if self.rolled >= TWIST_ANGLE:
                self.phase = "hold"


class VerticalPlaceController(scripted.ScriptedController):
    """`vertical_place`: carry the held object clear of the bowl if it is over it
    (`BOWL_NEAR`), turn its long axis upright (measured on the object), then lower it until
    its bottom is `PLACE_GAP` above the table."""

    first_phase = "clear"

    def __init__(self, rng: np.random.Generator | None = None, obj: str = BOTTLE.name):
        self.obj, self.half_length = obj, long_axis(obj)[1]
        self.end: float | None = None  # the end that goes up (`upright_error`)
        super().__init__(rng=rng)

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.phase == "clear":
            away = pose[:2] - np.array(POUR_TARGET)
            if np.linalg.norm(away) >= BOWL_NEAR:
                self.phase = "upright"
            else:
                goal = np.array(POUR_TARGET) + away / max(np.linalg.norm(away), 1e-9) * BOWL_CLEARANCE
                action[:2] = self._toward(pose[:2], goal)
                return
        error = upright_error(self.obj, Rotation.from_quat(pose[3:7]).as_matrix(), self.end)
        angle = float(np.linalg.norm(error))
        if self.phase == "upright":
            action[3:6] = error * min(1.0, TWIST_STEP / max(angle, 1e-9))
            if angle < 0.5 * UPRIGHT_TOL:
                self.phase = "lower"
        if self.phase == "lower":
            gap = pose[2] - self.half_length - TABLE_TOP
            action[2] = -min(scripted.LIFT_STEP, max(gap - PLACE_GAP, 0.0))


@register
class Twist(SimSkill):
    """Rolled at least 90 deg from where it began while held by at least 2 fingertips."""

    name, object_name, after, steps = "twist", PACKAGE.name, "lift_with_grasp", 29

    def met(self, env: DexSkillsSimEnv) -> bool:
        turned = Rotation.from_matrix(env.object_rot(self.obj) @ self.ref_rot.T).magnitude()
        return bool(turned >= TWIST_GOAL and self.held(env, 2))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return TwistController(rng=rng, obj=self.obj)


@register
class VerticalPlace(SimSkill):
    """Standing on its end on the table: long axis within 10 deg of vertical (the bottle's
    mouth up), bottom within 5 mm of the table, at rest."""

    name, object_name, after, steps = "vertical_place", BOTTLE.name, "twist", 39

    def met(self, env: DexSkillsSimEnv) -> bool:
        upright = np.linalg.norm(upright_error(self.obj, env.object_rot(self.obj))) < UPRIGHT_TOL
        bottom = env.object_pos(self.obj)[2] - long_axis(self.obj)[1] - TABLE_TOP
        return bool(upright and bottom < 0.005 and self.speed(env) < AT_REST)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return VerticalPlaceController(rng=rng, obj=self.obj)


class FlipController(scripted.ScriptedController):
    """`flip`: grasp the object from above and lift it (`grasp_controller`; the bottle lying),
    stand it on its end (`VerticalPlaceController`: the bottle's mouth up), open the hand and
    back it `FLIP_BACK_OFF` out of the palm, level. That stands the bottle up. The palm faced
    the sponge's top, so it falls face down only towards the hand: the hand rises over it,
    comes down behind it and pushes its upper end back over (`TOPPLE_*`)."""

    first_phase = "grasp"

    def __init__(self, rng: np.random.Generator | None = None, obj: str = BOTTLE.name):
        self.obj, self.size = obj, next(o for o in OBJECTS if o.name == obj).size
        self.grasp = grasp_controller(obj, rng, lying=True)
        self.stand = VerticalPlaceController(rng=rng, obj=obj)
        super().__init__(rng=rng)

    def reset(self) -> None:
        super().reset()
        self.opened, self.goal = 0, None

    def act(self, state: np.ndarray, object_pose: np.ndarray) -> np.ndarray:
        if self.phase == "grasp":
            action = self.grasp.act(state, object_pose)
            if self.grasp.phase == "hold":
                self.phase = "stand"
                if self.obj != BOTTLE.name:  # the end towards -y up: it falls face down towards +y, away from the bowl
                    axis = Rotation.from_quat(object_pose[3:7]).as_matrix()[:, long_axis(self.obj)[0]]
                    self.stand.end = -1.0 if axis[1] > 0 else 1.0
            return action
        if self.phase == "stand":
            self.stand.flange_rot = self.flange_rot
            action = self.stand.act(state, object_pose)
            bottom = object_pose[2] - self.stand.half_length - TABLE_TOP
            if self.stand.phase == "lower" and bottom <= PLACE_GAP + 0.001:
                self.phase = "open"
            return action
        return super().act(state, object_pose)

    def _out(self, ee_pos: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """The level unit vector out of the palm (away from the object it faced); outside a
        chain, whose flange orientation is unknown, away from the object's axis."""
        out = -self.flange_rot[:, 0] if self.flange_rot is not None else ee_pos - pose[:3]
        out = np.array([out[0], out[1], 0.0])
        return out / max(np.linalg.norm(out), 1e-9)

    def _goal(self, phase: str, ee_pos: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Where the flange goes in `phase`, fixed as the phase begins."""
        out, top = self._out(ee_pos, pose), pose[2] + self.stand.half_length
        if phase == "back":  # straight out of the palm: the fingers slide along the faces they held
            return ee_pos + FLIP_BACK_OFF * out
        if phase == "over":
            return np.array([ee_pos[0], ee_pos[1], top + TOPPLE_CLEAR])
        if phase == "across":  # past the object, the back of the hand towards it, centred on it
            half = np.abs(Rotation.from_quat(pose[3:7]).as_matrix().T @ out) @ (np.array(self.size) / 2)
            along = self.flange_rot[:, 2] if self.flange_rot is not None else np.zeros(3)
            return ee_pos - ((ee_pos - pose[:3]) @ out + half + TOPPLE_STANDOFF) * out + TOPPLE_SHIFT * along
        if phase == "down":
            return np.array([ee_pos[0], ee_pos[1], top - TOPPLE_DEPTH])
        return ee_pos + TOPPLE_PUSH * out  # push its upper end back towards where the hand was

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.phase == "open":
            open_fingers(action)
            self.opened += 1
            if self.opened >= OPEN_STEPS:
                self.phase, self.goal = "back", self._goal("back", ee_pos, pose)
        elif self.phase in _TOPPLE_ROUTE:
            then = "hold" if self.phase == "back" and self.obj == BOTTLE.name else _TOPPLE_ROUTE[self.phase]
            self._move(action, ee_pos, self.goal, 0.01, then=then)
            if self.phase == then and then != "hold":
                self.goal = self._goal(then, ee_pos, pose)


_TOPPLE_ROUTE = {"back": "over", "over": "across", "across": "down", "down": "push", "push": "hold"}


@register
class Flip(SimSkill):
    """The bottle, lying on its side when the skill begins, standing on its bottom (mouth up,
    as `vertical_place` judges it), at rest, and the hand clear of it: no fingertip on it, the
    flange `FLIP_CLEAR` from its axis (a wrist turning closer would knock it over). The
    sponge turned face down: the axis that pointed up when the skill began points down
    (within 10 deg), flat on the table, at rest, no fingertip on it."""

    name, object_name, after, steps = "flip", BOTTLE.name, "reach", 120
    objects, flips, turns_wrist = (BOTTLE.name, SPONGE.name), True, True

    def met(self, env: DexSkillsSimEnv) -> bool:
        rot, pos = env.object_rot(self.obj), env.object_pos(self.obj)
        if self.obj != BOTTLE.name:
            up_then = self.ref_rot.T @ np.array([0.0, 0.0, 1.0])  # in the object's frame
            face_down = (rot @ up_then)[2] < -np.cos(UPRIGHT_TOL)
            return bool(face_down and self.gap(env) < 0.005 and self.speed(env) < AT_REST and self.free(env))
        upright = np.linalg.norm(upright_error(self.obj, rot)) < UPRIGHT_TOL
        bottom = pos[2] - long_axis(self.obj)[1] - TABLE_TOP
        clear = np.linalg.norm((env.flange_pos() - pos)[:2]) >= FLIP_CLEAR
        return bool(upright and bottom < 0.005 and self.speed(env) < AT_REST and clear and self.free(env))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return FlipController(rng=rng, obj=self.obj)


class RotateController(scripted.GraspController):
    """`rotate`: close the grasp on the object where it stands (as `grasp` does, without the
    lift), then turn the hand `ROTATE_ANGLE` about the vertical through the object's centre,
    so that it turns in place on the table."""

    def __init__(self, rng: np.random.Generator | None = None, side: bool = False):
        if side:
            self.rot, self.point, self.approach = scripted.SIDE_GRASP, scripted.BOTTLE_GRASP_POINT, scripted.SIDE_APPROACH
            self.aligns = False
        super().__init__(rng=rng)

    def reset(self) -> None:
        super().reset()
        self.turned = 0.0

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.phase == "lift":  # the grasp has closed: turn instead of lifting
            self.phase = "turn"
        if self.phase != "turn":
            super()._act(action, ee_pos, contact, pose)
            return
        step = min(TWIST_STEP, ROTATE_ANGLE - self.turned)
        action[5] = step
        # Keep the object's centre where it is: the flange moves on a circle about it.
        action[:3] = (Rotation.from_rotvec([0.0, 0.0, step]).as_matrix() - np.eye(3)) @ (ee_pos - pose[:3])
        self.turned += step
        if self.turned >= ROTATE_ANGLE:
            self.phase = "hold"


@register
class PreRotate(PreGrasp):
    """As PreGrasp: the hand at the grasp pose around the object, no contact (Table I's
    "Pre" of Rotate)."""

    name, object_name = "pre_rotate", BOTTLE.name


@register
class Rotate(SimSkill):
    """Turned at least 45 deg about the vertical from where it began, fingertips on it
    (at least 2), still on the table."""

    name, object_name, after, steps = "rotate", BOTTLE.name, "pre_rotate", 45

    def met(self, env: DexSkillsSimEnv) -> bool:
        rel = env.object_rot(self.obj) @ self.ref_rot.T
        yaw = abs(np.arctan2(rel[1, 0], rel[0, 0]))
        on_table = abs(self.raised(env)) < 0.01
        return bool(yaw >= ROTATE_GOAL and on_table and env.fingertips_on(self.obj) >= 2)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return RotateController(rng=rng, side=self.obj == BOTTLE.name)
