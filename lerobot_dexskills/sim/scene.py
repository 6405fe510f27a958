"""The MuJoCo scene: UR5 + Allegro on a table with the paper's three objects.

Built with `mujoco.MjSpec` from the shared URDF (`robot_description`) so that MuJoCo and
Pinocchio see the same robot. Modelling choices, made for speed (the full scene must
step at well over 20x real time on one core) and for robust contacts:

- The arm is visual only (its collision meshes are kept as visuals, never collide);
  the hand collides through the primitive boxes and spheres of its URDF. The hand does
  not collide with itself.
- Every robot body is gravity compensated, and every joint is driven by a position
  actuator whose target the IK writes: the robot behaves like the position-controlled
  UR5 and Allegro.
- The objects are rigid bodies with soft contacts (no flex bodies). The bottle is a
  thin-walled box shell open at the top, holding a few small spheres to pour.
- MuJoCo's sleeping is on: bodies at rest cost nothing until touched.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from lerobot_dexskills.sim.robot_description import (
    ARM_JOINTS,
    EE_LINK,
    FINGERTIP_LINKS,
    FINGERTIP_RADIUS,
    HAND_JOINTS,
    PALM_LINK,
    ur5_allegro_urdf,
)

TIMESTEP = 0.005  # physics step (s): 10 substeps per 20 Hz control step
TABLE_TOP = 0.0  # the UR5 base stands on the table top, z = 0
# Collision bit masks: hand (2) touches objects and table (1), never itself.
_HAND_BITS = (2, 0)
_WORLD_BITS = (1, 3)
_NETFORCE = 3  # contact sensor reduction "netforce" (MJCF reduce="netforce")


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """A rigid object of the paper, with its measured size and mass."""

    name: str
    size: tuple[float, float, float]  # full extents x, y, z (m)
    mass: float  # kg
    rgba: tuple[float, float, float, float]
    solref: tuple[float, float] = (0.02, 1.0)  # MuJoCo default contact stiffness
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)


# Sponge: a soft contact (long time constant, wide impedance ramp) stands in for foam.
SPONGE = ObjectSpec("sponge", (0.16, 0.085, 0.045), 0.020, (0.95, 0.85, 0.2, 1), (0.05, 1.0), (0.3, 0.9, 0.01, 0.5, 2.0))
PACKAGE = ObjectSpec("package", (0.14, 0.075, 0.04), 0.015, (0.7, 0.5, 0.3, 1))
BOTTLE = ObjectSpec("bottle", (0.07, 0.07, 0.22), 0.220, (0.3, 0.6, 0.9, 0.6))
OBJECTS: tuple[ObjectSpec, ...] = (SPONGE, PACKAGE, BOTTLE)
BOTTLE_WALL = 0.005  # m
N_SPHERES = 6  # spheres poured from the bottle (capped: each adds contacts)
SPHERE_RADIUS = 0.009  # m
SPHERE_MASS = 0.002  # kg, included in the bottle's 220 g
POUR_TARGET = (0.55, -0.25)  # x, y of the bowl the bottle is poured over (m)

# Actuator gains: stiff arm (UR5 position control), compliant fingers (Allegro PD).
ARM_KP, ARM_DAMPRATIO, ARM_ARMATURE = 10000.0, 1.0, 0.1
HAND_KP, HAND_DAMPING, HAND_ARMATURE, HAND_FORCE = 3.0, 0.1, 0.002, 0.7

# A comfortable pose: flange 43 cm above the table pointing down, fingers open.
ARM_HOME = (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0)


def _mujoco_urdf() -> str:
    """The shared URDF with the MuJoCo compiler extension the import needs."""
    compiler = (
        '<mujoco><compiler balanceinertia="true" discardvisual="false" fusestatic="false" '
        'strippath="false" angle="radian"/></mujoco>'
    )
    return ur5_allegro_urdf().replace('<robot name="ur5_allegro">', f'<robot name="ur5_allegro">{compiler}', 1)


def _set_bits(geom: mujoco.MjsGeom, bits: tuple[int, int]) -> None:
    geom.contype, geom.conaffinity = bits


def _box_body(parent: mujoco.MjsBody, spec: ObjectSpec, pos: tuple[float, float, float]) -> mujoco.MjsBody:
    body = parent.add_body(name=spec.name, pos=pos)
    body.add_freejoint(name=f"{spec.name}_free")
    geom = body.add_geom(
        name=spec.name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in spec.size], mass=spec.mass,
        rgba=spec.rgba, solref=spec.solref, solimp=spec.solimp, friction=[1.0, 0.01, 0.001],
    )  # fmt: skip
    _set_bits(geom, _WORLD_BITS)
    return body


def _bottle_body(parent: mujoco.MjsBody, pos: tuple[float, float, float]) -> None:
    """A box shell (bottom, four walls, a shoulder ring leaving a 3.4 cm mouth) plus spheres."""
    sx, sy, sz = (s / 2 for s in BOTTLE.size)
    w = BOTTLE_WALL / 2
    mouth = 0.017  # half width of the opening
    # The walls stand on the bottom plate, so only the bottom touches the table (4 contacts
    # rather than 20 while the bottle stands).
    wz, wh = w, sz - w  # wall centre height and half height
    plates = [
        ((0, 0, -sz + w), (sx, sy, w)),  # bottom
        ((sx - w, 0, wz), (w, sy, wh)),
        ((-sx + w, 0, wz), (w, sy, wh)),
        ((0, sy - w, wz), (sx - 2 * w, w, wh)),
        ((0, -sy + w, wz), (sx - 2 * w, w, wh)),
    ]
    ring = (sx - mouth) / 2  # the four shoulder plates around the mouth
    for sign in (1, -1):
        plates.append(((sign * (mouth + ring), 0, sz - w), (ring, sy, w)))
        plates.append(((0, sign * (mouth + ring), sz - w), (mouth, ring, w)))
    shell_mass = BOTTLE.mass - N_SPHERES * SPHERE_MASS
    body = parent.add_body(name=BOTTLE.name, pos=pos)
    body.add_freejoint(name=f"{BOTTLE.name}_free")
    for i, (p, half) in enumerate(plates):
        geom = body.add_geom(
            name=f"{BOTTLE.name}_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=p, size=half, rgba=BOTTLE.rgba,
            mass=shell_mass / len(plates), friction=[1.0, 0.01, 0.001],
        )  # fmt: skip
        _set_bits(geom, _WORLD_BITS)
    for i in range(N_SPHERES):
        layer, k = divmod(i, 4)
        offset = 0.012
        ball = parent.add_body(
            name=f"sphere_{i}",
            pos=(pos[0] + offset * (1 if k % 2 else -1), pos[1] + offset * (1 if k // 2 else -1),
                 pos[2] - sz + BOTTLE_WALL + SPHERE_RADIUS + layer * 2.2 * SPHERE_RADIUS),
        )  # fmt: skip
        ball.add_freejoint(name=f"sphere_{i}_free")
        geom = ball.add_geom(
            name=f"sphere_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[SPHERE_RADIUS, 0, 0],
            mass=SPHERE_MASS, rgba=(0.9, 0.2, 0.2, 1), friction=[0.3, 0.005, 0.0001],
        )  # fmt: skip
        _set_bits(geom, _WORLD_BITS)


def _configure_robot(spec: mujoco.MjSpec) -> None:
    """Collision bits, gravity compensation, joint dynamics and position actuators."""
    hand_bodies = {PALM_LINK} | {b.name for b in spec.bodies if b.name.startswith("link_")}
    for body in spec.bodies:
        if body.name == "world":
            continue
        body.gravcomp = 1.0
        for geom in body.geoms:
            is_hand_primitive = body.name in hand_bodies and geom.type != mujoco.mjtGeom.mjGEOM_MESH
            if is_hand_primitive:
                _set_bits(geom, _HAND_BITS)
                geom.condim = 4  # torsional friction keeps grasped objects from spinning
                geom.friction = [1.2, 0.02, 0.001]
                geom.group = 3  # collision primitives: hidden in renders, meshes show the hand
            else:
                _set_bits(geom, (0, 0))
    # URDF friction/damping (e.g. Allegro friction=10) are far off; set sane values.
    for name in ARM_JOINTS:
        joint = spec.joint(name)
        joint.damping, joint.armature, joint.frictionloss = [0, 0, 0], ARM_ARMATURE, 0.0
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=ARM_KP, dampratio=ARM_DAMPRATIO)  # critically damped servo
    for name in HAND_JOINTS:
        joint = spec.joint(name)
        joint.damping, joint.armature, joint.frictionloss = [HAND_DAMPING, 0, 0], HAND_ARMATURE, 0.001
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=HAND_KP)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-HAND_FORCE, HAND_FORCE]
    for link in FINGERTIP_LINKS:
        tip = spec.body(link)
        tip.add_site(name=link, size=[FINGERTIP_RADIUS, 0, 0], rgba=(1, 0, 0, 0.3), group=4)
        pad = next(g for g in tip.geoms if g.contype)
        pad.name = f"{link}_pad"
        # The 3-axis tactile sensor: net contact force on the pad (world frame, exerted by
        # the pad on what it touches), computed by MuJoCo at every physics step.
        spec.add_sensor(name=f"{link}_force", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_GEOM,
                        objname=pad.name, intprm=[1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE), _NETFORCE, 1])  # fmt: skip
    spec.body(EE_LINK).add_site(name=EE_LINK, size=[0.01, 0, 0], group=4)


def _add_world(spec: mujoco.MjSpec) -> None:
    """Table, lights, camera, objects at their resting poses (tasks move them at reset)."""
    world = spec.worldbody
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    # Objects at rest (parked ones, the bottle's spheres) sleep: no contact solving for them
    # until something awake touches them.
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 640, 480
    world.add_light(pos=(0.5, 0, 1.5), dir=(0, 0, -1), diffuse=(0.7, 0.7, 0.7))
    world.add_camera(name="front", pos=(1.25, 0.0, 0.6), xyaxes=(0, 1, 0, -0.42, 0, 0.91))
    table = world.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.6, 0.6, 0.02), pos=(0.45, 0, TABLE_TOP - 0.02),
        rgba=(0.55, 0.45, 0.35, 1), friction=[0.8, 0.01, 0.001],
    )  # fmt: skip
    _set_bits(table, _WORLD_BITS)
    world.add_site(name="pour_target", pos=(*POUR_TARGET, TABLE_TOP + 0.001), size=(0.06, 0.001, 0),
                   type=mujoco.mjtGeom.mjGEOM_CYLINDER, rgba=(0.2, 0.8, 0.2, 0.5))  # fmt: skip
    _box_body(world, SPONGE, (0.45, 0.25, TABLE_TOP + SPONGE.size[2] / 2))
    _box_body(world, PACKAGE, (0.3, 0.3, TABLE_TOP + PACKAGE.size[2] / 2))
    _bottle_body(world, (0.25, -0.3, TABLE_TOP + BOTTLE.size[2] / 2))
    # Pour starts from an established grasp: this weld (off unless a task turns it on)
    # holds the bottle in the hand where the fingertip friction alone would not.
    spec.add_equality(name="bottle_in_hand", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                      name1=PALM_LINK, name2=BOTTLE.name, active=False)  # fmt: skip


@functools.cache
def _compiled() -> tuple[mujoco.MjSpec, mujoco.MjModel]:
    spec = mujoco.MjSpec.from_string(_mujoco_urdf())
    _configure_robot(spec)
    _add_world(spec)
    return spec, spec.compile()


def build_model() -> mujoco.MjModel:
    """A fresh copy of the compiled scene (compiling once per process, ~0.2 s)."""
    return _compiled()[1].__copy__()


def scene_xml() -> str:
    """The scene as MJCF, e.g. to open it in `python -m mujoco.viewer`."""
    return _compiled()[0].to_xml()
