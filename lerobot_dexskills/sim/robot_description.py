"""One URDF for the UR5 + right Allegro hand, shared by MuJoCo and Pinocchio.

Both kinematic models are built from the same string so that their frames agree by
construction (and a test checks that they do). Everything comes from the
`example-robot-data` wheel: no download at run time.

Changes made to the shipped URDFs, and why:
- `package://example-robot-data/...` mesh paths become absolute paths inside the wheel.
- The UR5 visual meshes are Collada (`.dae`), which MuJoCo cannot read: its collision
  `.stl` meshes are used as visuals instead.
- The hand's `palm_link` is bolted onto the UR5 `tool0` flange by a fixed joint; its
  wrist end lies `PALM_OFFSET` below the palm frame (the palm collision box spans
  z in [-0.095, 0]), plus a 1 cm adapter plate (`ADAPTER_THICKNESS`).
"""

from __future__ import annotations

import functools
import importlib.metadata
import re
from pathlib import Path

ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
# Allegro joints 0-3 index, 4-7 middle, 8-11 ring, 12-15 thumb: the release's finger0..finger3.
HAND_JOINTS: tuple[str, ...] = tuple(f"joint_{i}.0" for i in range(16))
FINGERTIP_LINKS: tuple[str, ...] = ("link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip")
EE_LINK = "tool0"  # the end-effector frame of observations and actions (UR5 flange)
PALM_LINK = "palm_link"  # the frame fingertip increments are expressed in
ADAPTER_THICKNESS = 0.01  # the plate between flange and palm (m; a geom in `sim.scene`)
PALM_OFFSET = 0.095 + ADAPTER_THICKNESS  # tool0 -> palm_link distance along the flange z axis (m)
FINGERTIP_RADIUS = 0.012  # radius of the Allegro fingertip collision sphere (m)


def _robots_dir() -> Path:
    """The `robots/` folder the example-robot-data wheel installs (it ships no Python module)."""
    dist = importlib.metadata.distribution("example-robot-data")
    for file in dist.files or ():
        if str(file).endswith("ur_description/urdf/ur5_robot.urdf"):
            return Path(dist.locate_file(file)).parents[2]
    raise FileNotFoundError("the example-robot-data wheel has no ur_description/urdf/ur5_robot.urdf")


def _body(urdf_text: str) -> str:
    """The content between `<robot ...>` and `</robot>`."""
    match = re.search(r"<robot[^>]*>(.*)</robot>", urdf_text, flags=re.S)
    if match is None:
        raise ValueError("not a URDF: no <robot> element")
    return match.group(1)


@functools.cache
def ur5_allegro_urdf() -> str:
    """The combined UR5 + Allegro URDF, with absolute mesh paths (cached)."""
    robots = _robots_dir()
    arm = (robots / "ur_description/urdf/ur5_robot.urdf").read_text()
    hand = (robots / "allegro_hand_description/urdf/allegro_right_hand.urdf").read_text()
    # The Allegro file redefines the materials the UR5 file defines; keep the first definition.
    hand = re.sub(r"(<material name=\"(black|white)\")>\s*<color[^>]*/>\s*</material>", r"\1/>", hand)
    arm = re.sub(r"meshes/ur5/visual/(\w+)\.dae", r"meshes/ur5/collision/\1.stl", arm)
    mount = (
        f'<joint name="tool0_palm_joint" type="fixed"><parent link="{EE_LINK}"/>'
        f'<child link="{PALM_LINK}"/><origin rpy="0 0 0" xyz="0 0 {PALM_OFFSET}"/></joint>'
    )
    text = f'<robot name="ur5_allegro">{_body(arm)}{_body(hand)}{mount}</robot>'
    return text.replace("package://example-robot-data/robots/", f"{robots}/")
