"""The MuJoCo scene: UR5 + Allegro on a table with the paper's three objects.

Built with `mujoco.MjSpec` from the shared URDF (`robot_description`) so that MuJoCo and
Pinocchio see the same robot. Modelling choices, made for speed (the full scene must
step at well over 20x real time on one core) and for robust contacts:

- The arm collides through capsules MuJoCo fits to its collision meshes (the meshes
  stay as visuals); the hand collides through the primitive boxes and spheres of its
  URDF, and a 1 cm adapter plate fills the gap between flange and palm. Robot geoms
  touch the world (table, floor, bowl, objects), never each other: the hand does not
  collide with itself or the arm. The shoulder link turns in place on its base and
  reaches nothing, so it has no capsule.
- Every robot body is gravity compensated, and every joint is driven by a position
  actuator whose target the IK writes: the robot behaves like the position-controlled
  UR5 and Allegro.
- The objects are rigid bodies with soft contacts (no flex bodies). The bottle is a
  thin-walled box shell open at the top, the package a closed carton open at one end
  above a low lip; either holds a few small spheres to pour into a walled bowl; a floor
  under the table catches whatever falls.
- Nothing is welded: grasps hold by friction alone, on elliptic cones with a high
  `impratio` (stiff friction). The servo-style ramp of joint targets in `sim_backend`
  keeps the arm from jerking held objects loose.
- MuJoCo's sleeping is on: bodies at rest cost nothing until touched.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from lerobot_dexskills.sim.robot_description import (
    ADAPTER_THICKNESS,
    ARM_JOINTS,
    EE_LINK,
    FINGERTIP_LINKS,
    FINGERTIP_RADIUS,
    HAND_JOINTS,
    PALM_LINK,
    PALM_OFFSET,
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


# Sponge: a soft contact (long time constant, wide impedance ramp) stands in for foam
# under the fingers; against the table the table's stiff contact rules (`SURFACE_*`).
SPONGE = ObjectSpec("sponge", (0.16, 0.085, 0.045), 0.020, (0.95, 0.85, 0.2, 1), (0.05, 1.0), (0.3, 0.9, 0.01, 0.5, 2.0))
PACKAGE = ObjectSpec("package", (0.14, 0.075, 0.04), 0.015, (0.7, 0.5, 0.3, 1))
BOTTLE = ObjectSpec("bottle", (0.07, 0.07, 0.22), 0.220, (0.3, 0.6, 0.9, 0.6))
OBJECTS: tuple[ObjectSpec, ...] = (SPONGE, PACKAGE, BOTTLE)
BOTTLE_WALL = 0.005  # m
PACKAGE_WALL = 0.004  # m
# The package's open end (its -x end) keeps a lip this high over its floor: a sphere resting
# against it rolls over only once the floor tips past acos(1 - lip / radius) = 51 deg towards
# the opening, so carrying (under 1 g sideways) keeps the spheres in and a pour empties it.
PACKAGE_SILL = 0.003  # m
N_SPHERES = 6  # spheres poured from the container (capped: each adds contacts)
SPHERE_RADIUS = 0.008  # m
SPHERE_MASS = 0.002  # kg (the bottle's 220 g include them)
POUR_TARGET = (0.55, -0.25)  # x, y of the bowl the bottle is poured over (m)
BOWL_RADIUS, BOWL_HEIGHT = 0.08, 0.045  # inner radius and wall height of the bowl (m)
FLOOR_Z = -0.72  # the floor under the table (m)
# Arm links that get a collision capsule (the shoulder turns in place and reaches nothing).
ARM_COLLISION_LINKS = ("upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")

# Hand collision geoms: grippy, slightly soft contacts (a 2 mm impedance ramp), like the
# Allegro's rubber fingertips; squeezed objects sink 1-3 mm into the pads.
PAD_FRICTION = (1.2, 0.02, 0.001)
PAD_SOLREF = (0.01, 1.0)
PAD_SOLIMP = (0.95, 0.99, 0.002, 0.5, 2.0)
# Noslip solver passes: none. With the servo targets ramped (`sim_backend`), a lifted package
# slips 0.2 mm per cm with 0, 1 or 3 passes alike, and each pass costs ~0.15 ms per step.
NOSLIP_ITERATIONS = 0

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


# The table, floor and bowl: their contact parameters rule every contact they make
# (geom priority), stiff so nothing sinks into them, and less grippy than the fingertip
# pads so that fingers pressing on an object drag it along the table.
SURFACE_FRICTION = (0.5, 0.01, 0.001)
SURFACE_SOLREF = (0.02, 1.0)
SURFACE_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)


def _surface(geom: mujoco.MjsGeom) -> None:
    """Make `geom` a static support surface (see `SURFACE_*`)."""
    _set_bits(geom, _WORLD_BITS)
    geom.priority = 1
    geom.friction, geom.solref, geom.solimp = list(SURFACE_FRICTION), list(SURFACE_SOLREF), list(SURFACE_SOLIMP)


def _box_body(parent: mujoco.MjsBody, spec: ObjectSpec, pos: tuple[float, float, float]) -> mujoco.MjsBody:
    body = parent.add_body(name=spec.name, pos=pos)
    body.add_freejoint(name=f"{spec.name}_free")
    geom = body.add_geom(
        name=spec.name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in spec.size], mass=spec.mass,
        rgba=spec.rgba, solref=spec.solref, solimp=spec.solimp, friction=[1.0, 0.01, 0.001],
    )  # fmt: skip
    _set_bits(geom, _WORLD_BITS)
    return body


def _package_body(parent: mujoco.MjsBody, pos: tuple[float, float, float]) -> None:
    """A closed carton of the package's size whose -x end is open above a `PACKAGE_SILL`
    lip: its outside (the faces that are touched, wiped and grasped) is the solid box's, and
    spheres put in it pour out of the open end when it is tipped end down. The walls stand on
    the bottom plate, so only the bottom touches the table, as the solid box did."""
    sx, sy, sz = (s / 2 for s in PACKAGE.size)
    w = PACKAGE_WALL / 2
    inner = sz - 2 * w  # half height between bottom and top plates
    plates = [
        ((0, 0, -sz + w), (sx, sy, w)),  # bottom
        ((0, 0, sz - w), (sx, sy, w)),  # top
        ((0, sy - w, 0), (sx, w, inner)),
        ((0, -sy + w, 0), (sx, w, inner)),
        ((sx - w, 0, 0), (w, sy - 2 * w, inner)),  # the closed end
        ((-sx + w, 0, -inner + PACKAGE_SILL / 2), (w, sy - 2 * w, PACKAGE_SILL / 2)),  # the lip
    ]
    body = parent.add_body(name=PACKAGE.name, pos=pos)
    body.add_freejoint(name=f"{PACKAGE.name}_free")
    for i, (p, half) in enumerate(plates):
        geom = body.add_geom(
            name=f"{PACKAGE.name}_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=p, size=half, rgba=PACKAGE.rgba,
            mass=PACKAGE.mass / len(plates), solref=PACKAGE.solref, solimp=PACKAGE.solimp, friction=[1.0, 0.01, 0.001],
        )  # fmt: skip
        _set_bits(geom, _WORLD_BITS)


def _bottle_body(parent: mujoco.MjsBody, pos: tuple[float, float, float]) -> None:
    """A box shell (bottom, four walls, a 45 deg funnel shoulder around a 4.4 cm mouth) plus
    spheres. The funnel matters: off a flat shoulder, spheres stay stuck in its corners
    however far the bottle tips."""
    sx, sy, sz = (s / 2 for s in BOTTLE.size)
    w = BOTTLE_WALL / 2
    mouth = 0.022  # half width of the opening: two spheres side by side pass it
    drop = sx - mouth  # height of the funnel (45 deg: as tall as it is wide)
    # The walls stand on the bottom plate, so only the bottom touches the table (4 contacts
    # rather than 20 while the bottle stands).
    wz, wh = w - drop / 2, sz - w - drop / 2  # wall centre height and half height
    identity = (1.0, 0.0, 0.0, 0.0)
    plates = [
        ((0, 0, -sz + w), (sx, sy, w), identity),  # bottom
        ((sx - w, 0, wz), (w, sy, wh), identity),
        ((-sx + w, 0, wz), (w, sy, wh), identity),
        ((0, sy - w, wz), (sx - 2 * w, w, wh), identity),
        ((0, -sy + w, wz), (sx - 2 * w, w, wh), identity),
    ]
    slope = drop * np.sqrt(2) / 2 + w  # half length of a funnel plate along its slope
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)  # half-angle terms of the 45 deg tilt
    centre = (sx + mouth) / 2
    for sign in (1, -1):
        plates.append(((sign * centre, 0, sz - drop / 2), (slope, sy, w), (c, 0, sign * s, 0)))
        plates.append(((0, sign * centre, sz - drop / 2), (sx, slope, w), (c, -sign * s, 0, 0)))
    shell_mass = BOTTLE.mass - N_SPHERES * SPHERE_MASS
    body = parent.add_body(name=BOTTLE.name, pos=pos)
    body.add_freejoint(name=f"{BOTTLE.name}_free")
    for i, (p, half, quat) in enumerate(plates):
        geom = body.add_geom(
            name=f"{BOTTLE.name}_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=p, size=half, quat=quat, rgba=BOTTLE.rgba,
            mass=shell_mass / len(plates), friction=[0.3, 0.005, 0.0001],  # smooth: the spheres roll out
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
    """Collision geometry and bits, gravity compensation, joint dynamics, position actuators."""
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
                geom.friction = list(PAD_FRICTION)
                geom.solref, geom.solimp = list(PAD_SOLREF), list(PAD_SOLIMP)
                geom.group = 3  # collision primitives: hidden in renders, meshes show the hand
            else:
                _set_bits(geom, (0, 0))
    # Capsules fitted to each link's collision mesh (its bounding box: conservative).
    spec.compiler.fitaabb = True
    for name in ARM_COLLISION_LINKS:
        body = spec.body(name)
        mesh = next(g for g in body.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH)
        capsule = body.add_geom(name=f"{name}_collision", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                                meshname=mesh.meshname, group=3)  # fmt: skip
        _set_bits(capsule, _HAND_BITS)
    # The adapter plate bolting the palm onto the flange (visible and colliding).
    plate = spec.body(PALM_LINK).add_geom(
        name="adapter_plate", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.045, ADAPTER_THICKNESS / 2, 0],
        pos=[0, 0, -PALM_OFFSET + ADAPTER_THICKNESS / 2], rgba=(0.6, 0.6, 0.62, 1), mass=0.05,
    )  # fmt: skip
    _set_bits(plate, _HAND_BITS)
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
    spec.option.noslip_iterations = NOSLIP_ITERATIONS
    # Objects at rest (parked ones, the bottle's spheres) sleep: no contact solving for them
    # until something awake touches them.
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 640, 480
    world.add_light(pos=(0.5, 0, 1.5), dir=(0, 0, -1), diffuse=(0.7, 0.7, 0.7))
    world.add_camera(name="front", pos=(1.25, 0.0, 0.6), xyaxes=(0, 1, 0, -0.42, 0, 0.91))
    world.add_camera(name="side", pos=(0.5, -0.85, 0.45), xyaxes=(1, 0, 0, 0, 0.45, 0.89))  # from the right
    table = world.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.6, 0.6, 0.02), pos=(0.45, 0, TABLE_TOP - 0.02),
        rgba=(0.55, 0.45, 0.35, 1),
    )  # fmt: skip
    _surface(table)
    _surface(world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(2, 2, 0.1), pos=(0, 0, FLOOR_Z),
                            rgba=(0.3, 0.3, 0.32, 1)))  # fmt: skip
    _add_bowl(world)
    _box_body(world, SPONGE, (0.45, 0.25, TABLE_TOP + SPONGE.size[2] / 2))
    _package_body(world, (0.3, 0.3, TABLE_TOP + PACKAGE.size[2] / 2))
    _bottle_body(world, (0.25, -0.3, TABLE_TOP + BOTTLE.size[2] / 2))


def _add_bowl(world: mujoco.MjsBody, walls: int = 12, wall: float = 0.01) -> None:
    """The pour target: a static ring of `walls` box walls on the table at `POUR_TARGET`,
    their inner faces `BOWL_RADIUS` from its axis. The table is its floor: a thin floor
    plate would let a falling sphere (up to 1 cm per physics step) tunnel into it."""
    x, y = POUR_TARGET
    rgba = (0.85, 0.85, 0.8, 1)
    half_width = (BOWL_RADIUS + wall) * np.tan(np.pi / walls) + 1e-3  # neighbouring walls overlap at the corners
    bowl = world.add_body(name="bowl", pos=(x, y, TABLE_TOP))
    floor = bowl.add_geom(name="bowl_floor", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(BOWL_RADIUS, 0.0005, 0),
                          pos=(0, 0, 0.0005), rgba=rgba)  # fmt: skip
    _set_bits(floor, (0, 0))  # seen, never touched
    for k in range(walls):
        angle = 2 * np.pi * k / walls
        r = BOWL_RADIUS + wall / 2
        geom = bowl.add_geom(
            name=f"bowl_wall_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=(wall / 2, half_width, BOWL_HEIGHT / 2),
            pos=(r * np.cos(angle), r * np.sin(angle), BOWL_HEIGHT / 2),
            quat=(np.cos(angle / 2), 0, 0, np.sin(angle / 2)), rgba=rgba,
        )  # fmt: skip
        _surface(geom)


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
