"""The MuJoCo backend of `ur5_allegro`: the scene of `lerobot_dexskills.sim.scene`.

`command()` writes the joint targets and advances the physics by one control period
(1/fps), so simulated time advances with the control loop. Fingertip forces come from
the scene's MuJoCo contact sensors, one per fingertip pad (net contact force, see
`sim.scene`), turned into the force on the fingertip in its own frame: what a 3-axis
magnetic tactile sensor reports. They are sampled once per control period, at its last
physics step.

`checkpoint()` / `restore()` return the simulator exactly to a state it was in
(`envs.prep_cache` resumes the experts run at reset from there).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from lerobot_dexskills.robots.ur5_allegro.backend import BackendReading
from lerobot_dexskills.sim.robot_description import ARM_JOINTS, FINGERTIP_LINKS, HAND_JOINTS
from lerobot_dexskills.sim.scene import ARM_HOME, build_model


HOME_Q = np.array([*ARM_HOME, *np.zeros(len(HAND_JOINTS))])  # arm at home, hand open
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION  # the physics state, warm starts included


class MujocoBackend:
    """Simulated UR5 + Allegro + tactile fingertips."""

    name = "sim"

    def __init__(self, fps: int):
        self.fps = fps
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None

    @property
    def is_connected(self) -> bool:
        return self.data is not None

    def connect(self) -> None:
        m = self.model = build_model()
        self.data = mujoco.MjData(m)
        joints = (*ARM_JOINTS, *HAND_JOINTS)
        self._qadr = np.array([m.joint(n).qposadr[0] for n in joints])
        self._vadr = np.array([m.joint(n).dofadr[0] for n in joints])
        self._act = np.array([m.actuator(n).id for n in joints])
        self._tip_geom = np.array([m.geom(f"{link}_pad").id for link in FINGERTIP_LINKS])
        self._tip_force = np.concatenate([m.sensor_adr[m.sensor(f"{link}_force").id] + np.arange(3)
                                          for link in FINGERTIP_LINKS])  # fmt: skip
        self._tip_site = np.array([m.site(link).id for link in FINGERTIP_LINKS])
        self.substeps = round(1.0 / (self.fps * m.opt.timestep))
        if self.substeps < 1:
            raise ValueError(f"control rate {self.fps} Hz is faster than the physics step {m.opt.timestep} s")
        self.reset()

    def reset(self, q: np.ndarray | None = None) -> None:
        """Clear every simulator state (contacts, warm starts, sleep included) and put the
        robot at joint angles `q` (22,; default: the home pose) at rest, objects at the
        scene's defaults: what follows depends on nothing that ran before."""
        mujoco.mj_resetData(self.model, self.data)
        self.set_robot(HOME_Q if q is None else q)

    def set_robot(self, q: np.ndarray) -> None:
        """Place the robot at `q` (22,) at rest, holding that pose."""
        self.data.qpos[self._qadr] = q
        self.data.qvel[self._vadr] = 0.0
        self.data.ctrl[self._act] = q
        mujoco.mj_forward(self.model, self.data)

    def read(self) -> BackendReading:
        d = self.data
        return BackendReading(q=d.qpos[self._qadr].copy(), dq=d.qvel[self._vadr].copy(),
                              fingertip_force=self._fingertip_forces())  # fmt: skip

    def body_pose(self, name: str) -> np.ndarray:
        """Position and (x, y, z, w) quaternion (7,) of body `name`, e.g. a task object: the
        scene state a robot does not observe, for the env and the in-process scripted expert."""
        body = self.data.body(name)
        return np.concatenate([body.xpos, body.xquat[[1, 2, 3, 0]]])

    def _fingertip_forces(self) -> np.ndarray:
        """(4, 3) force on each fingertip in its frame; the sensors give the pads' push in
        the world frame, i.e. minus the force on them."""
        world = self.data.sensordata[self._tip_force].reshape(-1, 1, 3)
        rot = self.data.site_xmat[self._tip_site].reshape(-1, 3, 3)
        return -(world @ rot)[:, 0]

    def command(self, q_target: np.ndarray) -> None:
        """Ramp the joint targets linearly to `q_target` over the control period, as the UR5's
        servo interpolation does: a step change of target would jerk the arm (tens of m/s^2
        for a 1 cm step) and shake held objects loose."""
        start = self.data.ctrl[self._act].copy()
        for i in range(1, self.substeps + 1):
            self.data.ctrl[self._act] = start + (q_target - start) * (i / self.substeps)
            mujoco.mj_step(self.model, self.data)

    def physics_state(self) -> np.ndarray:
        """The integration state and the sleep counters (a copy): what the simulation from
        here depends on, as a key (`envs.prep_cache`)."""
        state = np.empty(mujoco.mj_stateSize(self.model, INTEGRATION))
        mujoco.mj_getState(self.model, self.data, state, INTEGRATION)
        return np.concatenate([state, self.data.tree_asleep])

    def checkpoint(self) -> mujoco.MjData:
        """A copy of the whole simulator state for `restore()` (~0.6 MB). Not the integration
        state alone: after `mj_step` the positions, sensors and contacts lag it by a step, and
        the sleep state (on, `sim.scene`) is not part of it."""
        return copy.copy(self.data)

    def restore(self, checkpoint: mujoco.MjData) -> None:
        """Return to `checkpoint()`: every quantity the same, bit for bit."""
        mujoco.mj_copyData(self.data, self.model, checkpoint)

    def disconnect(self) -> None:
        self.model = self.data = None
