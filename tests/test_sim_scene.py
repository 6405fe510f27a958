"""The MuJoCo scene and the Pinocchio kinematics built from the same URDF."""

import mujoco
import numpy as np
import pytest

from lerobot_dexskills.sim.kinematics import Ur5AllegroKinematics
from lerobot_dexskills.sim.robot_description import ARM_JOINTS, EE_LINK, FINGERTIP_LINKS, HAND_JOINTS
from lerobot_dexskills.sim.scene import BOTTLE, OBJECTS, build_model


@pytest.fixture(scope="module")
def kin():
    return Ur5AllegroKinematics()


def test_scene_has_robot_objects_and_paper_masses():
    m = build_model()
    assert m.nu == len(ARM_JOINTS) + len(HAND_JOINTS)
    assert m.nflex == 0  # rigid bodies only: flex bodies break the speed target
    for obj in OBJECTS:
        body = m.body(obj.name)
        mass = m.body_subtreemass[body.id] if obj is not BOTTLE else None
        if mass is not None:
            assert mass == pytest.approx(obj.mass)
    spheres = sum(m.body(f"sphere_{i}").mass[0] for i in range(6))
    assert m.body(BOTTLE.name).mass[0] + spheres == pytest.approx(BOTTLE.mass)


def test_pinocchio_and_mujoco_kinematics_agree(kin):
    m = build_model()
    d = mujoco.MjData(m)
    adr = [m.joint(n).qposadr[0] for n in (*ARM_JOINTS, *HAND_JOINTS)]
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(np.maximum(kin.lower, -3), np.minimum(kin.upper, 3))
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        s = kin.state(q)
        np.testing.assert_allclose(s.ee_pos, d.site(EE_LINK).xpos, atol=1e-9)
        np.testing.assert_allclose(s.ee_rot, d.site(EE_LINK).xmat.reshape(3, 3), atol=1e-9)
        np.testing.assert_allclose(s.fingertip_pos, [d.site(n).xpos for n in FINGERTIP_LINKS], atol=1e-9)
        for quat, name in zip(s.fingertip_quat, FINGERTIP_LINKS, strict=True):
            mj_quat = np.zeros(4)
            mujoco.mju_mat2Quat(mj_quat, d.site(name).xmat)
            assert abs(abs(quat @ mj_quat[[1, 2, 3, 0]]) - 1) < 1e-9  # same rotation; (x, y, z, w) vs MuJoCo's (w, x, y, z)


def test_ik_reaches_pose_and_fingertips_within_limits(kin):
    q0 = np.zeros(22)
    q0[:6] = (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0)
    q0[6:] = np.tile([0.0, 0.5, 0.4, 0.3], 4)
    s0 = kin.state(q0)
    target = s0.ee_pos + [0.03, -0.02, -0.04]
    tips = s0.tips_in_palm + [0.01, 0.0, -0.01]
    q = q0
    for _ in range(3):
        q = kin.solve(q, target, s0.ee_rot, tips)
    s = kin.state(q)
    np.testing.assert_allclose(s.ee_pos, target, atol=1e-4)
    np.testing.assert_allclose(s.tips_in_palm[:3], tips[:3], atol=1e-3)
    assert np.all(q >= kin.lower) and np.all(q <= kin.upper)
