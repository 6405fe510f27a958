"""The grasping skills: reach, pre_grasp, grasp, lift_with_grasp, transport_forward, place,
release, setup_position, shake_up, shake_down (palm down from above; the bottle from the side).

Each `SimSkill` binds its goal to its expert. The natural order (`after`) is the chain
reach -> pre_grasp -> grasp -> lift_with_grasp -> transport_forward -> place -> release ->
setup_position; the shakes start from a lifted object.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lerobot_dexskills.envs import scripted
from lerobot_dexskills.envs.sim_skill import AT_REST, POSE_TOL, SimSkill, register
from lerobot_dexskills.sim.scene import BOTTLE, PACKAGE, SPONGE

if TYPE_CHECKING:
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

START_FLANGE = np.array([0.3, 0.0, 0.25])  # flange position of the setup pose (m)
HOLD_STEPS = 20  # 1 s at 20 Hz: how long Lift with Grasp must hold the object up
TRANSPORT = 0.12  # flange travel along +x of transport_forward (m); the goal needs 0.10
OPEN_STEPS = 8  # fingertip steps (CLOSE_STEP each) away from the object when releasing
RETREAT = 0.05  # flange rise after opening the hand (m)
SHAKE_AMPLITUDE, SHAKE_GOAL, SHAKE_CYCLES = 0.08, 0.05, 2  # flange stroke, object stroke the goal needs (m)
SHAKE_SPEED = 0.6  # a shake's step cap, of the free-space one: ~10 steps a stroke, as a hand shakes at ~1 Hz
PLACE_GAP = 0.002  # the expert lowers the object's bottom to this height above the table (m)


def grasp_controller(obj: str, rng: np.random.Generator | None, stop_at: str | None = None,
                     lying: bool = False) -> scripted.GraspController:  # fmt: skip
    """The grasp expert for `obj`: palm down from above, the upright bottle from the side (the
    bottle `lying` on its side: from above)."""
    if obj != BOTTLE.name:
        return scripted.GraspController(rng=rng, stop_at=stop_at)
    cls = scripted.LyingBottleGraspController if lying else scripted.SideGraspController
    return cls(rng=rng, stop_at=stop_at)


def grasp_pose(env: DexSkillsSimEnv, obj: str, lying: bool = False) -> np.ndarray:
    """The flange position of the grasp of `obj` where it is now."""
    c = grasp_controller(obj, None, lying=lying)
    return scripted.grasp_flange_pos(env.object_pos(obj), c.hand_rot(env.object_rot(obj)), c.point)


class FlangeController(scripted.ScriptedController):
    """Moves the flange through `waypoints(start)` (start: the flange when the skill begins),
    fingers still, then holds: the arm-only skills."""

    first_phase = "move"

    def reset(self) -> None:
        super().reset()
        self.route: list[np.ndarray] | None = None

    def waypoints(self, start: np.ndarray) -> list[np.ndarray]:
        raise NotImplementedError

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.route is None:
            self.route = self.waypoints(ee_pos.copy())
        if self.route:
            self._move(action, ee_pos, self.route[0], 0.01, then="move")
            if np.linalg.norm(self.route[0] - ee_pos) < 0.01:
                self.route.pop(0)


class LiftController(FlangeController):
    """`lift_with_grasp`: raise the held object `LIFT_HEIGHT`, the grip unchanged."""

    def waypoints(self, start: np.ndarray) -> list[np.ndarray]:
        return [start + np.array([0.0, 0.0, scripted.LIFT_HEIGHT])]


class TransportController(FlangeController):
    """`transport_forward`: carry the held object `TRANSPORT` along +x at its height."""

    def waypoints(self, start: np.ndarray) -> list[np.ndarray]:
        return [start + np.array([TRANSPORT, 0.0, 0.0])]


class SetupController(FlangeController):
    """`setup_position`: the hand opened first if it still touches something (task B places the
    package and goes straight back), then up to the setup height (clear of the table), then across."""

    def reset(self) -> None:
        super().reset()
        self.opening: int | None = None  # fingertip-opening steps left

    def waypoints(self, start: np.ndarray) -> list[np.ndarray]:
        return [np.array([start[0], start[1], max(start[2], START_FLANGE[2])]), START_FLANGE.copy()]

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.opening is None:
            self.opening = OPEN_STEPS if contact.any() else 0
        if self.opening:
            open_fingers(action)
            self.opening -= 1
        else:
            super()._act(action, ee_pos, contact, pose)


def open_fingers(action: np.ndarray) -> None:
    """One step of every fingertip away from a grasped object (the reverse of the grasp's closing)."""
    for i in range(4):  # fingers open towards palm +z, the thumb towards -z
        action[6 + 3 * i + 2] = -scripted.CLOSE_STEP if i == 3 else scripted.CLOSE_STEP


class ShakeController(FlangeController):
    """`shake_up` (`direction` +1) / `shake_down` (-1): `SHAKE_CYCLES` strokes of
    `SHAKE_AMPLITUDE` away from the start and back, the grip unchanged."""

    def __init__(self, rng: np.random.Generator | None = None, direction: float = 1.0):
        self.direction = direction
        super().__init__(rng=rng)
        self.max_step *= SHAKE_SPEED

    def waypoints(self, start: np.ndarray) -> list[np.ndarray]:
        away = start + np.array([0.0, 0.0, self.direction * SHAKE_AMPLITUDE])
        return [away, start.copy()] * SHAKE_CYCLES


class PlaceController(scripted.ScriptedController):
    """`place`: lower the held object until its bottom is `PLACE_GAP` above the table."""

    first_phase = "lower"

    def __init__(self, rng: np.random.Generator | None = None, half_height: float = 0.0):
        self.half_height = half_height
        super().__init__(rng=rng)

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        gap = pose[2] - self.half_height
        action[2] = -min(scripted.LIFT_STEP, max(gap - PLACE_GAP, 0.0))


class ReleaseController(scripted.ScriptedController):
    """`release`: open every fingertip away from the object (the reverse of the grasp's
    closing), then raise the hand `RETREAT`."""

    first_phase = "open"

    def reset(self) -> None:
        super().reset()
        self.opened, self.top = 0, None

    def _act(self, action: np.ndarray, ee_pos: np.ndarray, contact: np.ndarray, pose: np.ndarray) -> None:
        if self.phase == "open":
            open_fingers(action)
            self.opened += 1
            if self.opened >= OPEN_STEPS:
                self.phase, self.top = "retreat", ee_pos[2] + RETREAT
        elif self.phase == "retreat":
            action[2] = min(scripted.LIFT_STEP, max(self.top - ee_pos[2], 0.0))


@register
class Reach(SimSkill):
    """Flange within 3 cm of the pre-grasp pose (above the object, the bottle: beside it), no contact."""

    name, object_name, steps = "reach", SPONGE.name, 8

    def met(self, env: DexSkillsSimEnv) -> bool:
        goal = grasp_pose(env, self.obj, self.lying) + grasp_controller(self.obj, None, lying=self.lying).approach
        return bool(np.linalg.norm(env.flange_pos() - goal) < 0.03 and self.free(env))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return grasp_controller(self.obj, rng, stop_at="approach", lying=self.lying)


@register
class PreGrasp(SimSkill):
    """Flange within 2 cm of the grasp pose (fingers around the object), no contact."""

    name, object_name, after, steps = "pre_grasp", PACKAGE.name, "reach", 6

    def met(self, env: DexSkillsSimEnv) -> bool:
        return bool(np.linalg.norm(env.flange_pos() - grasp_pose(env, self.obj, self.lying)) < POSE_TOL and self.free(env))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return grasp_controller(self.obj, rng, stop_at="close", lying=self.lying)


@register
class Grasp(SimSkill):
    """At least 3 fingertips on the object and the object raised 1 cm (it follows the hand)."""

    name, object_name, after, steps = "grasp", PACKAGE.name, "pre_grasp", 22

    def met(self, env: DexSkillsSimEnv) -> bool:
        return bool(self.held(env) and self.raised(env) > 0.01)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return grasp_controller(self.obj, rng, lying=self.lying)


@register
class LiftWithGrasp(SimSkill):
    """Raised at least 5 cm with at least 3 fingertips on it, so for 1 s (20 steps)."""

    name, object_name, after, steps = "lift_with_grasp", PACKAGE.name, "grasp", 23

    def begin(self, env: DexSkillsSimEnv) -> None:
        super().begin(env)
        self.held_steps = 0

    def met(self, env: DexSkillsSimEnv) -> bool:
        up = self.held(env) and self.raised(env) >= 0.05
        self.held_steps = self.held_steps + 1 if up else 0
        return self.held_steps >= HOLD_STEPS

    def expert(self, rng=None) -> scripted.ScriptedController:
        return LiftController(rng=rng)


@register
class TransportForward(SimSkill):
    """Moved at least 10 cm along +x, off the table (bottom 1 cm above it) and held."""

    name, object_name, after, steps = "transport_forward", PACKAGE.name, "lift_with_grasp", 6

    def met(self, env: DexSkillsSimEnv) -> bool:
        moved = env.object_pos(self.obj)[0] - self.ref_pos[0]
        return bool(moved >= 0.10 and self.gap(env) > 0.01 and self.held(env, 2))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return TransportController(rng=rng)


@register
class Place(SimSkill):
    """Flat on the table (bottom within 5 mm of it, tilt < 10 deg), still held, at rest:
    opening the hand drops it less than 1 cm."""

    name, object_name, after, steps = "place", PACKAGE.name, "transport_forward", 21

    def met(self, env: DexSkillsSimEnv) -> bool:
        flat = self.gap(env) < 0.005 and self.tilt(env) < np.deg2rad(10)
        return bool(flat and self.held(env, 2) and self.speed(env) < AT_REST)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return PlaceController(rng=rng, half_height=self.half_height)


@register
class Release(SimSkill):
    """No fingertip on anything and the object at rest."""

    name, object_name, after, steps = "release", PACKAGE.name, "place", 31

    def met(self, env: DexSkillsSimEnv) -> bool:
        return bool(self.free(env) and self.speed(env) < AT_REST)

    def expert(self, rng=None) -> scripted.ScriptedController:
        return ReleaseController(rng=rng)


@register
class SetupPosition(SimSkill):
    """Flange within 2 cm of the setup pose, no contact."""

    name, object_name, after, steps = "setup_position", PACKAGE.name, "release", 24

    def met(self, env: DexSkillsSimEnv) -> bool:
        return bool(np.linalg.norm(env.flange_pos() - START_FLANGE) < POSE_TOL and self.free(env))

    def expert(self, rng=None) -> scripted.ScriptedController:
        return SetupController(rng=rng)


class Shake(SimSkill):
    """`SHAKE_CYCLES` strokes of the object of at least 5 cm away from where it began
    (up or down) and back within 2 cm, held by at least 2 fingertips throughout."""

    direction: float
    object_name, after, steps = PACKAGE.name, "lift_with_grasp", 30

    def begin(self, env: DexSkillsSimEnv) -> None:
        super().begin(env)
        self.cycles, self.away = 0, False

    def met(self, env: DexSkillsSimEnv) -> bool:
        if env.fingertips_on(self.obj) < 2:
            self.cycles, self.away = 0, False  # dropped
            return False
        stroke = self.direction * self.raised(env)
        if stroke >= SHAKE_GOAL:
            self.away = True
        elif self.away and abs(stroke) < 0.02:
            self.cycles, self.away = self.cycles + 1, False
        return self.cycles >= SHAKE_CYCLES

    def expert(self, rng=None) -> scripted.ScriptedController:
        return ShakeController(rng=rng, direction=self.direction)


@register
class ShakeUp(Shake):
    name, direction = "shake_up", 1.0


@register
class ShakeDown(Shake):
    name, direction = "shake_down", -1.0
