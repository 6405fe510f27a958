"""Allegro Hand v4 over CAN (python-can): joint PD control on the hand's position broadcast.

The hand broadcasts one position frame per finger every `period_ms`; each complete cycle
(all four fingers) gives one PD update and four torque frames. A torque is never written
from a partial cycle. Faults (data stale for longer than `stale_s`, a reading outside the
joint limits, a fault bit in the hand's status) turn the torque off at once and are raised
by the next `read()` / `set_target()`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import can
import numpy as np

from lerobot_dexskills.robots.ur5_allegro.hardware import allegro_codec as codec
from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault

logger = logging.getLogger(__name__)

N_JOINTS = 16
INFO_TIMEOUT_S = 0.5


class AllegroHand:
    """Driver of one hand; `bus_factory` opens the python-can bus (injectable for tests)."""

    def __init__(self, bus_factory: Callable[[], can.BusABC], lower: np.ndarray, upper: np.ndarray, *,
                 kp: np.ndarray | float, kd: np.ndarray | float, torque_limit_nm: np.ndarray | float,
                 period_ms: int = 3, device_id: int = 0,
                 stale_s: float = 0.01, range_margin_rad: float = 0.2,
                 clock: Callable[[], float] = time.monotonic):  # fmt: skip
        self._bus_factory = bus_factory
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        # per joint (16) or one for every joint
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.torque_limit_nm = np.asarray(torque_limit_nm, float)
        self.period_ms, self.device_id = period_ms, device_id
        self.stale_s, self.range_margin_rad = stale_s, range_margin_rad
        self.clock = clock
        self.bus: can.BusABC | None = None
        self.info: codec.HandInfo | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._running = False
        self._fault: HardwareFault | None = None
        self._cycle = np.zeros(N_JOINTS)
        self._arrived = np.zeros(codec.N_FINGERS, dtype=bool)
        self.q = np.zeros(N_JOINTS)
        self.dq = np.zeros(N_JOINTS)
        self.stamp: float | None = None  # clock() of the last complete cycle
        self.target: np.ndarray | None = None
        self.cycles = 0  # complete cycles (each one PD update)
        self.incomplete_cycles = 0  # cycles a finger frame was missing from

    @property
    def is_connected(self) -> bool:
        return self.bus is not None

    def _send(self, command: int, data: bytes = b"", remote: bool = False) -> None:
        self.bus.send(can.Message(arbitration_id=codec.arbitration_id(command, self.device_id), data=data,
                                  is_extended_id=False, is_remote_frame=remote))  # fmt: skip

    def connect(self) -> None:
        """Open the bus, check the hand answers without a fault, start the broadcast and PD."""
        try:
            self.bus = self._bus_factory()
        except (OSError, can.CanError) as exc:
            raise HardwareFault(f"Allegro hand: cannot open the CAN bus ({exc}); is the interface up "
                                "(`ip link set can0 up type can bitrate 1000000`)?") from exc  # fmt: skip
        try:
            self._send(codec.CMD_SET_PERIOD, codec.encode_period(0))  # quiet while asking for info
            self.info = self._request_info()
            if self.info.faults:
                raise HardwareFault(f"Allegro hand reports {', '.join(self.info.faults)}; not enabling it")
            self._send(codec.CMD_TORQUE, codec.encode_torques(np.zeros(4)))
            self._send(codec.CMD_SYSTEM_ON)
            self._running = True
            self._thread = threading.Thread(target=self._receive_loop, name="allegro-can", daemon=True)
            self._thread.start()
            self._send(codec.CMD_SET_PERIOD, codec.encode_period(self.period_ms))
            self._wait_first_cycle()
        except BaseException:
            self.disconnect()
            raise
        logger.info("Allegro hand connected (hw %#x, fw %#x, %s, %d C)", self.info.hardware_version,
                    self.info.firmware_version, "left" if self.info.left_hand else "right",
                    self.info.temperature_c)  # fmt: skip

    def _request_info(self) -> codec.HandInfo:
        self._send(codec.CMD_INFO, remote=True)
        deadline = time.monotonic() + INFO_TIMEOUT_S
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is not None and not msg.is_remote_frame and codec.split_id(msg.arbitration_id) == (
                    codec.CMD_INFO, self.device_id):  # fmt: skip
                return codec.decode_info(msg.data)
        raise HardwareFault(f"Allegro hand (device {self.device_id}) does not answer the info request "
                            f"within {INFO_TIMEOUT_S} s: is it powered and on this CAN channel?")  # fmt: skip

    def _wait_first_cycle(self) -> None:
        deadline = time.monotonic() + INFO_TIMEOUT_S
        while self.stamp is None and self._fault is None and time.monotonic() < deadline:
            time.sleep(0.001)
        self._raise_fault()
        if self.stamp is None:
            raise HardwareFault(f"Allegro hand sends no joint positions within {INFO_TIMEOUT_S} s of "
                                f"setting a {self.period_ms} ms broadcast")  # fmt: skip

    def _receive_loop(self) -> None:
        while self._running:
            try:
                msg = self.bus.recv(timeout=0.05)
            except can.CanError as exc:
                self.fault(f"Allegro hand: CAN receive failed ({exc})")
                return
            if msg is not None:
                self.handle(msg)

    def handle(self, msg: can.Message) -> None:
        """One frame from the hand: collect finger positions; a complete cycle runs the PD."""
        command, device = codec.split_id(msg.arbitration_id)
        if device != self.device_id or msg.is_remote_frame or self._fault is not None:
            return
        if command == codec.CMD_INFO:
            info = codec.decode_info(msg.data)
            if info.faults:
                self.fault(f"Allegro hand reports {', '.join(info.faults)}")
            return
        finger = command - codec.CMD_POSITION
        if not 0 <= finger < codec.N_FINGERS:
            return
        q = codec.decode_positions(msg.data)
        joints = slice(4 * finger, 4 * finger + 4)
        outside = (q < self.lower[joints] - self.range_margin_rad) | (q > self.upper[joints] + self.range_margin_rad)
        if outside.any():
            j = 4 * finger + int(np.flatnonzero(outside)[0])
            self.fault(f"Allegro joint {j} reads {q[j - 4 * finger]:.3f} rad, outside its limits "
                       f"[{self.lower[j]:.3f}, {self.upper[j]:.3f}] by more than {self.range_margin_rad} rad")  # fmt: skip
            return
        if self._arrived[finger]:  # a new cycle began before this one completed: drop it
            self.incomplete_cycles += 1
            self._arrived[:] = False
        self._cycle[joints] = q
        self._arrived[finger] = True
        if self._arrived.all():
            self._arrived[:] = False
            self._complete_cycle()

    def _complete_cycle(self) -> None:
        now = self.clock()
        with self._lock:
            if self.stamp is not None and now > self.stamp:
                velocity = (self._cycle - self.q) / (now - self.stamp)
                self.dq += 0.5 * (velocity - self.dq)  # light low-pass on the finite difference
            self.q, self.stamp = self._cycle.copy(), now
            self.cycles += 1
            if self.target is None:
                self.target = self.q.copy()  # hold where the hand is
            torque = self.kp * (self.target - self.q) - self.kd * self.dq
        self._write_torques(codec.torque_to_pwm(torque, self.torque_limit_nm))

    def _write_torques(self, pwm: np.ndarray) -> None:
        for finger in range(codec.N_FINGERS):
            self._send(codec.CMD_TORQUE + finger, codec.encode_torques(pwm[4 * finger : 4 * finger + 4]))

    def fault(self, message: str) -> None:
        """Record the first fault and turn the torque off now."""
        if self._fault is None:
            self._fault = HardwareFault(message)
            logger.error("%s: hand torque off", message)
        self.torque_off()

    def torque_off(self) -> None:
        if self.bus is None:
            return
        try:
            self._write_torques(np.zeros(N_JOINTS, dtype=int))
            self._send(codec.CMD_SYSTEM_OFF)
        except can.CanError as exc:
            logger.error("Allegro hand: could not send torque off (%s)", exc)

    def _raise_fault(self) -> None:
        if self._fault is not None:
            raise self._fault

    def age(self) -> float:
        """Seconds since the last complete cycle (inf before the first); never a fault."""
        stamp = self.stamp
        return float("inf") if stamp is None else self.clock() - stamp

    def read(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(q (16,), dq (16,), timestamp) of the last complete cycle; raises on a fault or stale data."""
        self._raise_fault()
        with self._lock:
            q, dq, stamp = self.q.copy(), self.dq.copy(), self.stamp
        age = self.clock() - stamp
        if age > self.stale_s:
            self.fault(f"Allegro hand data is {1e3 * age:.0f} ms old (limit {1e3 * self.stale_s:.0f} ms): "
                       "position frames missing or late")  # fmt: skip
            self._raise_fault()
        return q, dq, stamp

    def set_target(self, q: np.ndarray) -> None:
        """Joint targets (16,) for the PD loop, clipped to the joint limits."""
        self._raise_fault()
        with self._lock:
            self.target = np.clip(np.asarray(q, float), self.lower, self.upper)

    def disconnect(self) -> None:
        """Torque off, servo off, broadcast off, bus closed: always, whatever happened before."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self.bus is not None:
            self.torque_off()
            try:
                self._send(codec.CMD_SET_PERIOD, codec.encode_period(0))
            except can.CanError:
                pass
            self.bus.shutdown()
            self.bus = None
