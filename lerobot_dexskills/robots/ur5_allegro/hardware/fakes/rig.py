"""The whole rig faked: a UR controller process (RTDE + Dashboard), a simulated Allegro
hand on a `virtual` CAN channel and a Xela-style tactile server, wired into the same
`HardwareBackend` the robot builds for the real rig. Only the control interface is an
in-process fake (`FakeControlInterface`): the real one needs the controller's URScript
runtime."""

from __future__ import annotations

import random
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import can
import numpy as np

from lerobot_dexskills.robots.ur5_allegro.hardware.allegro_can import AllegroHand
from lerobot_dexskills.robots.ur5_allegro.hardware.arm_rtde import UR5Arm, ur_rtde_factories
from lerobot_dexskills.robots.ur5_allegro.hardware.backend import HardwareBackend
from lerobot_dexskills.robots.ur5_allegro.hardware.config import HardwareConfig
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.allegro_sim import SimulatedAllegroHand
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.control import FakeControlInterface
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.tactile_servers import FakeXelaServer
from lerobot_dexskills.robots.ur5_allegro.hardware.tactile_sources import TactileCalibration, XelaWebsocketSource
from lerobot_dexskills.sim.scene import ARM_HOME


class FakeURController:
    """`rtde_server.py` in a subprocess (run as a script: it imports nothing of the
    package, so it starts in milliseconds) on its own loopback address (127.x.y.z: ur_rtde's
    ports are fixed, so parallel fakes need distinct hosts)."""

    def __init__(self, q0: tuple[float, ...], version: str = "5.11.1.108318", unlock_hold_s: float = 5.0):
        self.host = f"127.{random.randint(1, 254)}.{random.randint(1, 254)}.{random.randint(2, 254)}"
        self.process = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("rtde_server.py")), self.host,
             "--version", version, "--q0", ",".join(map(str, q0)),
             "--unlock-hold-s", str(unlock_hold_s)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
        if self.process.stdout.readline().strip() != "ready":
            raise RuntimeError("the fake UR controller did not start")
        self._lock = threading.Lock()

    def send(self, line: str) -> None:
        with self._lock:
            self.process.stdin.write(line + "\n")
            self.process.stdin.flush()

    def dashboard_log(self) -> list[str]:
        self.send("log")
        return self.process.stdout.readline().removeprefix("log ").strip().split("|")

    def close(self) -> None:
        self.process.kill()
        self.process.wait()


class FakeRig:
    """Start every fake; `backend()` builds a `HardwareBackend` on them (a new hand
    driver, arm driver and tactile client each time, like a fresh `connect`)."""

    def __init__(self, hand_lower: np.ndarray, hand_upper: np.ndarray, config: HardwareConfig | None = None,
                 protective_stop_after: int | None = None):  # fmt: skip
        self.config = config or HardwareConfig()
        self.hand_lower, self.hand_upper = hand_lower, hand_upper
        self.protective_stop_after = protective_stop_after
        self.ur = FakeURController(tuple(ARM_HOME))
        self.can_channel = f"fake-allegro-{uuid.uuid4().hex[:8]}"
        self.hand = SimulatedAllegroHand(self.can_channel, q0=np.clip(np.zeros(16), hand_lower, hand_upper))
        self.tactile = FakeXelaServer()
        self.control: FakeControlInterface | None = None

    def _control(self, host: str, hz: float) -> FakeControlInterface:
        self.control = FakeControlInterface(hz, self.ur.send, self.protective_stop_after)
        return self.control

    def backend(self) -> HardwareBackend:
        h = self.config
        factories = ur_rtde_factories() | {"control": self._control}
        arm = UR5Arm(self.ur.host, **factories, servo_hz=h.ur_servo_hz, max_joint_speed=h.ur_max_joint_speed,
                     lookahead_s=h.ur_lookahead_s, gain=h.ur_gain, watchdog_hz=h.ur_watchdog_hz)  # fmt: skip
        hand = AllegroHand(lambda: can.Bus(channel=self.can_channel, interface="virtual"), self.hand_lower,
                           self.hand_upper, kp=h.allegro_kp, kd=h.allegro_kd,
                           torque_limit_nm=h.allegro_torque_limit_nm, period_ms=h.allegro_period_ms,
                           stale_s=h.allegro_stale_s, range_margin_rad=h.allegro_range_margin_rad)  # fmt: skip
        tactile = XelaWebsocketSource(self.tactile.url, h.tactile_sensor_ids, h.tactile_timeout_s)
        return HardwareBackend(arm, hand, tactile, TactileCalibration())

    def close(self) -> None:
        self.tactile.close()
        self.hand.close()
        self.ur.close()

