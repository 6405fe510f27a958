"""A simulated Allegro Hand v4 on a python-can bus (a thread answering the v4 protocol).

Joints follow a damped first-order model, dq = PWM / (1200 * damping), integrated at the
broadcast period. Faults for tests: `drop_finger` (that finger's frames are not sent),
`delay_s` (every broadcast late by this much), `stop_broadcast`, `override` (a joint
reads a given angle), `status` (the info frame's status bits).
"""

from __future__ import annotations

import threading
import time

import can
import numpy as np

from lerobot_dexskills.robots.ur5_allegro.hardware import allegro_codec as codec


class SimulatedAllegroHand:
    def __init__(self, channel: str, interface: str = "virtual", device_id: int = 0, damping: float = 0.05,
                 q0: np.ndarray | None = None):  # fmt: skip
        self.bus = can.Bus(channel=channel, interface=interface)
        self.device_id, self.damping = device_id, damping
        self.q = np.zeros(16) if q0 is None else np.array(q0, float)
        self.pwm = np.zeros(16)
        self.servo_on = False
        self.period_ms = 0
        self.status = 0
        self.drop_finger: int | None = None
        self.delay_s = 0.0
        self.stop_broadcast = False
        self.override: dict[int, float] = {}
        self.torque_frames = 0
        self._running = True
        self._thread = threading.Thread(target=self._run, name="fake-allegro", daemon=True)
        self._thread.start()

    def _send(self, command: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=codec.arbitration_id(command, self.device_id), data=data,
                                  is_extended_id=False))  # fmt: skip

    def _handle(self, msg: can.Message) -> None:
        command, device = codec.split_id(msg.arbitration_id)
        if device != self.device_id:
            return
        if command == codec.CMD_INFO and msg.is_remote_frame:
            status = self.status | (codec.STATUS_SERVO_ON if self.servo_on else 0)
            self._send(codec.CMD_INFO, codec.encode_info(codec.HandInfo(0x0402, 0x0406, False, 38, status)))
        elif command == codec.CMD_SET_PERIOD:
            self.period_ms = msg.data[0]
        elif command in (codec.CMD_SYSTEM_ON, codec.CMD_SYSTEM_OFF):
            self.servo_on = command == codec.CMD_SYSTEM_ON
        elif codec.CMD_TORQUE <= command < codec.CMD_TORQUE + 4:
            finger = command - codec.CMD_TORQUE
            self.pwm[4 * finger : 4 * finger + 4] = codec.decode_torques(msg.data)
            self.torque_frames += 1

    def _run(self) -> None:
        next_broadcast = time.monotonic()
        while self._running:
            timeout = max(0.0, next_broadcast - time.monotonic()) if self.period_ms else 0.01
            msg = self.bus.recv(timeout=timeout)
            if msg is not None:
                self._handle(msg)
            if self.period_ms and time.monotonic() >= next_broadcast:
                dt = self.period_ms / 1000
                next_broadcast = max(next_broadcast + dt, time.monotonic())
                if self.servo_on:
                    self.q += dt * self.pwm / (codec.PWM_PER_NM * self.damping)
                if not self.stop_broadcast:
                    if self.delay_s:
                        time.sleep(self.delay_s)
                    self._broadcast()

    def _broadcast(self) -> None:
        q = self.q.copy()
        for joint, value in self.override.items():
            q[joint] = value
        for finger in range(codec.N_FINGERS):
            if finger != self.drop_finger:
                self._send(codec.CMD_POSITION + finger, codec.encode_positions(q[4 * finger : 4 * finger + 4]))

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self.bus.shutdown()
