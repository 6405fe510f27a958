"""A stand-in for `ur_rtde.RTDEControlInterface` (which needs the controller's URScript
runtime): records every call, forwards each servo target to the fake RTDE server so the
received joints follow it, paces periods with the clock, and can trigger a protective
stop after a given number of servo calls."""

from __future__ import annotations

import datetime
import threading
import time
from collections.abc import Callable


class FakeControlInterface:
    def __init__(self, hz: float, send_to_server: Callable[[str], None], protective_stop_after: int | None = None):
        self.period = 1.0 / hz
        self._send = send_to_server
        self.protective_stop_after = protective_stop_after
        self.calls: list[tuple[str, tuple]] = []
        self.servo_targets: list[list[float]] = []
        self.watchdog_kicks = 0
        self.connected = True
        self._lock = threading.Lock()

    def _record(self, name: str, *args) -> None:
        with self._lock:
            self.calls.append((name, args))

    def names(self) -> list[str]:
        with self._lock:
            return [name for name, _ in self.calls]

    def initPeriod(self) -> datetime.timedelta:  # noqa: N802  (ur_rtde's names)
        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, start: datetime.timedelta) -> None:  # noqa: N802
        time.sleep(max(0.0, start.total_seconds() + self.period - time.monotonic()))

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:  # noqa: N802
        self._record("setWatchdog", min_frequency)
        return True

    def kickWatchdog(self) -> bool:  # noqa: N802
        self.watchdog_kicks += 1
        return True

    def servoJ(self, q, speed, acceleration, time_s, lookahead_time, gain) -> bool:  # noqa: N802
        if not self.connected:
            raise RuntimeError("RTDE control interface is not connected")
        self._record("servoJ", tuple(q), speed, acceleration, time_s, lookahead_time, gain)
        self.servo_targets.append(list(q))
        self._send("target " + " ".join(f"{v:.9f}" for v in q))
        if self.protective_stop_after is not None and len(self.servo_targets) == self.protective_stop_after:
            self._send("protective_stop")
        return True

    def servoStop(self, a: float = 10.0) -> bool:  # noqa: N802
        self._record("servoStop", a)
        return True

    def stopScript(self) -> None:  # noqa: N802
        self._record("stopScript")

    def reuploadScript(self) -> bool:  # noqa: N802
        self._record("reuploadScript")
        return True

    def disconnect(self) -> None:
        self._record("disconnect")
        self.connected = False
