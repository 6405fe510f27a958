"""UR5 over RTDE (`ur_rtde`): state from `RTDEReceiveInterface`, motion from a servo
thread streaming `servoJ` through `RTDEControlInterface`.

The robot sends a joint target at 20 Hz; the servo thread runs at the controller's rate
(125 Hz CB3, 500 Hz e-Series) and moves its command toward the latest target by at most
`max_joint_speed / rate` per tick, paced by `initPeriod`/`waitPeriod`, kicking the RTDE
watchdog every tick. A protective or emergency stop, a failed servo call or a lost
connection ends the stream (`servoStop`) and is raised by the next `read`/`set_target`.
Recovery is never automatic: see `recover.py` (`dexskills ur-recover`).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault

logger = logging.getLogger(__name__)

RECEIVE_VARIABLES = ["timestamp", "actual_q", "actual_qd", "actual_TCP_pose", "robot_mode", "safety_mode",
                     "safety_status_bits", "runtime_state", "robot_status_bits"]  # fmt: skip
CB3_HZ, ESERIES_HZ = 125.0, 500.0
RECOVER_HINT = "clear the cause, then run `dexskills ur-recover --host {host}` (nothing recovers by itself)"


def controller_version(polyscope: str) -> tuple[int, int]:
    """(major, minor) of a Dashboard `PolyscopeVersion` answer ("URSoftware 5.11.1..." or "5.11.1...")."""
    match = re.search(r"(\d+)\.(\d+)", polyscope)
    if match is None:
        raise HardwareFault(f"cannot read the controller's software version from {polyscope!r}")
    return int(match.group(1)), int(match.group(2))


def servo_rate(polyscope: str) -> float:
    """The controller's servo rate; refuses controllers without RTDE (CB2, CB3 before 3.3)."""
    major, minor = controller_version(polyscope)
    if (major, minor) < (3, 3):
        raise HardwareFault(f"UR controller software {major}.{minor} has no RTDE interface (CB2 and CB3 "
                            "before 3.3): update to CB3 3.3+ or use an e-Series controller")  # fmt: skip
    return ESERIES_HZ if major >= 5 else CB3_HZ


class UR5Arm:
    """The arm's driver. The factories build `ur_rtde`'s interfaces (injectable for tests):
    `receive(host, hz, variables)`, `control(host, hz)`, `dashboard(host)` (connected)."""

    def __init__(self, host: str, receive: Callable[..., Any], control: Callable[..., Any],
                 dashboard: Callable[[str], Any], *, servo_hz: float | None = None, max_joint_speed: float = 1.0,
                 lookahead_s: float = 0.1, gain: float = 300.0, watchdog_hz: float = 10.0):  # fmt: skip
        self.host = host
        self._make_receive, self._make_control, self._make_dashboard = receive, control, dashboard
        self.servo_hz = servo_hz
        self.max_joint_speed, self.lookahead_s, self.gain, self.watchdog_hz = max_joint_speed, lookahead_s, gain, watchdog_hz
        self.receive: Any = None
        self.control: Any = None
        self._lock = threading.Lock()
        self._target: np.ndarray | None = None
        self._command: np.ndarray | None = None
        self._thread: threading.Thread | None = None
        self._running = False
        self._fault: HardwareFault | None = None
        self.tick_times: list[float] = []  # perf_counter() of each servo tick (benchmarks)

    @property
    def is_connected(self) -> bool:
        return self.receive is not None

    def connect(self) -> None:
        try:
            dashboard = self._make_dashboard(self.host)
        except RuntimeError as exc:
            raise HardwareFault(f"UR controller at {self.host} does not answer on the Dashboard server "
                                f"(port 29999): {exc}") from exc  # fmt: skip
        try:
            rate = servo_rate(dashboard.polyscopeVersion())
        finally:
            dashboard.disconnect()
        self.servo_hz = self.servo_hz or rate
        try:
            self.receive = self._make_receive(self.host, self.servo_hz, RECEIVE_VARIABLES)
            self._check_safety()
            self.control = self._make_control(self.host, self.servo_hz)
            self.control.setWatchdog(self.watchdog_hz)
        except RuntimeError as exc:  # ur_rtde's connection errors
            self.disconnect()
            raise HardwareFault(f"UR controller at {self.host}: RTDE connection failed ({exc}); RTDE needs "
                                "CB3 software 3.3+ or an e-Series controller in remote control") from exc  # fmt: skip
        except BaseException:
            self.disconnect()
            raise
        self._command = np.array(self.receive.getActualQ())
        self._target = self._command.copy()
        self._running = True
        self._thread = threading.Thread(target=self._servo_loop, name="ur5-servo", daemon=True)
        self._thread.start()
        logger.info("UR5 at %s connected, servoJ at %.0f Hz", self.host, self.servo_hz)

    def _check_safety(self) -> None:
        """Raise (once recorded) when the controller is stopped or the connection is gone."""
        r = self.receive
        if not r.isConnected():
            self._set_fault(f"UR5 at {self.host}: RTDE connection lost")
        elif r.isEmergencyStopped():
            self._set_fault(f"UR5 emergency stop: {RECOVER_HINT.format(host=self.host)}")
        elif r.isProtectiveStopped():
            self._set_fault(f"UR5 protective stop: {RECOVER_HINT.format(host=self.host)}")
        if self._fault is not None:
            raise self._fault

    def _set_fault(self, message: str) -> None:
        if self._fault is None:
            self._fault = HardwareFault(message)
            logger.error("%s: arm stopped", message)

    def _servo_loop(self) -> None:
        step_cap = self.max_joint_speed / self.servo_hz
        dt = 1.0 / self.servo_hz
        try:
            while self._running:
                start = self.control.initPeriod()
                self._check_safety()
                with self._lock:
                    self._command = self._command + np.clip(self._target - self._command, -step_cap, step_cap)
                    command = self._command.tolist()
                if not self.control.servoJ(command, 0.0, 0.0, dt, self.lookahead_s, self.gain):
                    self._set_fault(f"UR5 at {self.host}: servoJ refused (is the control script running?)")
                    break
                self.control.kickWatchdog()
                self.tick_times.append(time.perf_counter())
                self.control.waitPeriod(start)
        except HardwareFault:
            pass
        except RuntimeError as exc:
            self._set_fault(f"UR5 at {self.host}: servo stream failed ({exc})")
        finally:
            self._stop_stream()

    def _stop_stream(self) -> None:
        try:
            if self.control is not None:
                self.control.servoStop()
        except RuntimeError as exc:
            logger.error("UR5: servoStop failed (%s); the controller's watchdog stops the arm", exc)

    def read(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(q (6,), dq (6,), controller timestamp (s)); raises on a stop or a lost connection."""
        if self._fault is not None:
            raise self._fault
        self._check_safety()
        r = self.receive
        return np.array(r.getActualQ()), np.array(r.getActualQd()), float(r.getTimestamp())

    def set_target(self, q: np.ndarray) -> None:
        """The joint target (6,) the servo thread moves toward."""
        if self._fault is not None:
            raise self._fault
        with self._lock:
            self._target = np.asarray(q, float).copy()

    def stop(self) -> None:
        """End the servo stream (servoStop); the arm decelerates and holds."""
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
            self._thread = None

    def disconnect(self) -> None:
        """Stop streaming, stop the control script, close both interfaces: always."""
        self.stop()
        if self.control is not None:
            self._stop_stream()
            for call in (self.control.stopScript, self.control.disconnect):
                try:
                    call()
                except RuntimeError as exc:
                    logger.error("UR5: %s failed (%s)", call.__name__, exc)
            self.control = None
        if self.receive is not None:
            self.receive.disconnect()
            self.receive = None


def ur_rtde_factories() -> dict[str, Callable[..., Any]]:
    """The real `ur_rtde` interfaces (imported here: the `hardware` extra)."""
    import dashboard_client
    import rtde_control
    import rtde_receive

    def dashboard(host: str):
        client = dashboard_client.DashboardClient(host)
        client.connect()
        return client

    return {"receive": lambda host, hz, variables: rtde_receive.RTDEReceiveInterface(host, hz, variables),
            "control": lambda host, hz: rtde_control.RTDEControlInterface(host, hz),
            "dashboard": dashboard}  # fmt: skip

