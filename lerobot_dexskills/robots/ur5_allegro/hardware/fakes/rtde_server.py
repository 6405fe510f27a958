"""A UR controller's RTDE v2 server and Dashboard server, in pure Python, for the real
`ur_rtde` clients. Run it in its own process (`python rtde_server.py HOST`): the
native clients hold the GIL while they wait for its answers.

RTDE (port 30004): messages `size:u16 type:u8 payload`, big endian; handled: V (protocol
version), v (controller version), O (output recipe), I (input recipe), S (start),
P (pause), and U data packages streamed at the recipe's frequency. Dashboard (29999): the
text commands `ur-recover` and the drivers use.

Stdin drives the simulated arm, one command per line: `target q0..q5` (the joint target a
fake control interface streams; the arm follows it with a 20 ms time constant),
`protective_stop`, `emergency_stop`, `drop` (close the RTDE connections). The first
stdout line is `ready`.
"""

from __future__ import annotations

import argparse
import math
import socket
import struct
import sys
import threading
import time

V6 = "VECTOR6D"
TYPES: dict[str, str] = {
    "timestamp": "DOUBLE", "target_q": V6, "target_qd": V6, "target_qdd": V6, "target_current": V6,
    "target_moment": V6, "actual_q": V6, "actual_qd": V6, "actual_current": V6, "joint_control_output": V6,
    "actual_TCP_pose": V6, "actual_TCP_speed": V6, "actual_TCP_force": V6, "target_TCP_pose": V6,
    "target_TCP_speed": V6, "actual_digital_input_bits": "UINT64", "joint_temperatures": V6,
    "actual_execution_time": "DOUBLE", "robot_mode": "INT32", "joint_mode": "VECTOR6INT32",
    "safety_mode": "INT32", "safety_status": "INT32", "actual_tool_accelerometer": "VECTOR3D",
    "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE", "actual_momentum": "DOUBLE",
    "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE", "actual_robot_current": "DOUBLE",
    "actual_joint_voltage": V6, "actual_digital_output_bits": "UINT64", "runtime_state": "UINT32",
    "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE", "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE", "robot_status_bits": "UINT32", "safety_status_bits": "UINT32",
    "ft_raw_wrench": V6, "payload": "DOUBLE", "payload_cog": "VECTOR3D", "payload_inertia": V6,
    "actual_current_as_torque": V6, "tool_output_mode": "UINT8", "tool_digital_output0_mode": "UINT8",
    "tool_digital_output1_mode": "UINT8", "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32",
}  # fmt: skip
for _i in range(48):
    TYPES[f"output_int_register_{_i}"] = "INT32"
    TYPES[f"output_double_register_{_i}"] = "DOUBLE"
PACK = {"DOUBLE": ">d", "VECTOR6D": ">6d", "VECTOR3D": ">3d", "INT32": ">i", "UINT32": ">I", "UINT64": ">Q",
        "VECTOR6INT32": ">6i", "UINT8": ">B"}  # fmt: skip

SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
BIT_NORMAL, BIT_PROTECTIVE, BIT_EMERGENCY = 1 << 0, 1 << 2, 1 << 7
ROBOT_MODE_RUNNING = 7


class Arm:
    """The simulated arm: joints chase the streamed target; safety state as RTDE reports it."""

    def __init__(self, q0: list[float]):
        self.q = list(q0)
        self.qd = [0.0] * 6
        self.target = list(q0)
        self.safety_mode = SAFETY_NORMAL
        self.t0 = time.monotonic()
        self.lock = threading.Lock()
        self.dashboard_log: list[str] = []
        self.unlock_allowed_at = 0.0

    def step(self, dt: float) -> None:
        with self.lock:
            if self.safety_mode != SAFETY_NORMAL:
                self.qd = [0.0] * 6
                return
            gain = 1.0 - math.exp(-dt / 0.02)
            new = [q + gain * (t - q) for q, t in zip(self.q, self.target, strict=True)]
            self.qd = [(n - q) / dt for n, q in zip(new, self.q, strict=True)]
            self.q = new

    def values(self) -> dict[str, object]:
        with self.lock:
            bits = {SAFETY_NORMAL: BIT_NORMAL, SAFETY_PROTECTIVE_STOP: BIT_PROTECTIVE,
                    SAFETY_ROBOT_EMERGENCY_STOP: BIT_EMERGENCY}[self.safety_mode]  # fmt: skip
            return {"timestamp": time.monotonic() - self.t0, "actual_q": self.q, "target_q": self.target,
                    "actual_qd": self.qd, "safety_mode": self.safety_mode, "safety_status": self.safety_mode,
                    "safety_status_bits": bits, "robot_mode": ROBOT_MODE_RUNNING, "runtime_state": 2,
                    "robot_status_bits": 0b1011, "speed_scaling": 1.0, "target_speed_fraction": 1.0,
                    "actual_TCP_pose": [0.4, 0.0, 0.4, 0.0, math.pi, 0.0]}  # fmt: skip


def _pack(type_name: str, value: object) -> bytes:
    fmt = PACK[type_name]
    if value is None:
        value = [0] * int(fmt[1]) if fmt[1].isdigit() else 0
    if type_name == "VECTOR6INT32" and not isinstance(value, list):
        value = [value] * 6
    return struct.pack(fmt, *value) if isinstance(value, list) else struct.pack(fmt, value)


def _message(kind: str, payload: bytes = b"") -> bytes:
    return struct.pack(">HB", 3 + len(payload), ord(kind)) + payload


def _recv_exact(conn: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            raise ConnectionError("client closed")
        data += chunk
    return data


class RTDEServer:
    def __init__(self, host: str, port: int, arm: Arm, version: tuple[int, int, int, int]):
        self.arm, self.version = arm, version
        self.sock = socket.create_server((host, port), reuse_port=False)
        self.connections: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            conn, _ = self.sock.accept()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.connections.append(conn)
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        recipe: list[str] = []
        frequency = 125.0
        streaming = threading.Event()
        lock = threading.Lock()

        def send(data: bytes) -> None:
            with lock:
                conn.sendall(data)

        def stream() -> None:
            period, next_t = 1.0 / frequency, time.monotonic()
            while streaming.is_set():
                values = self.arm.values()
                send(_message("U", bytes([1]) + b"".join(_pack(TYPES[n], values.get(n)) for n in recipe)))
                next_t += period
                time.sleep(max(0.0, next_t - time.monotonic()))

        try:
            while True:
                size, kind = struct.unpack(">HB", _recv_exact(conn, 3))
                payload = _recv_exact(conn, size - 3)
                kind = chr(kind)
                if kind == "V":
                    (requested,) = struct.unpack(">H", payload)
                    send(_message("V", bytes([requested == 2])))
                elif kind == "v":
                    send(_message("v", struct.pack(">4I", *self.version)))
                elif kind == "O":
                    (frequency,) = struct.unpack(">d", payload[:8])
                    recipe = [n for n in payload[8:].decode().split(",") if n]
                    types = [TYPES.get(n, "NOT_FOUND") for n in recipe]
                    send(_message("O", bytes([1]) + ",".join(types).encode()))
                elif kind == "I":
                    names = [n for n in payload.decode().split(",") if n]
                    send(_message("I", bytes([2]) + ",".join("INT32" if "int" in n else "DOUBLE" for n in names).encode()))
                elif kind == "S":
                    send(_message("S", b"\x01"))
                    streaming.set()
                    threading.Thread(target=stream, daemon=True).start()
                elif kind == "P":
                    streaming.clear()
                    send(_message("P", b"\x01"))
        except (ConnectionError, OSError):
            streaming.clear()
            conn.close()

    def drop(self) -> None:
        for conn in self.connections:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class DashboardServer:
    """The text commands of port 29999 that `ur-recover` and the drivers send."""

    def __init__(self, host: str, port: int, arm: Arm, polyscope: str):
        self.arm, self.polyscope = arm, polyscope
        self.sock = socket.create_server((host, port))
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            conn, _ = self.sock.accept()
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _answer(self, command: str) -> str:
        arm = self.arm
        arm.dashboard_log.append(command)
        if command == "PolyscopeVersion":
            return self.polyscope
        if command == "close safety popup":
            return "closing safety popup"
        if command == "unlock protective stop":
            if arm.safety_mode != SAFETY_PROTECTIVE_STOP:
                return "Cannot unlock protective stop, robot is not in protective stop"
            if time.monotonic() < arm.unlock_allowed_at:
                return "Protective stop cannot be released within 5 seconds of it being triggered"
            arm.safety_mode = SAFETY_NORMAL
            return "Protective stop releasing"
        if command == "safetystatus":
            return {SAFETY_NORMAL: "Safetystatus: NORMAL", SAFETY_PROTECTIVE_STOP: "Safetystatus: PROTECTIVE_STOP",
                    SAFETY_ROBOT_EMERGENCY_STOP: "Safetystatus: ROBOT_EMERGENCY_STOP"}[arm.safety_mode]  # fmt: skip
        if command == "robotmode":
            return "Robotmode: RUNNING"
        if command == "is in remote control":
            return "true"
        return f"could not understand: '{command}'"

    def _serve(self, conn: socket.socket) -> None:
        with conn, conn.makefile("rw", newline="\n") as f:
            f.write("Connected: Universal Robots Dashboard Server\n")
            f.flush()
            for line in f:
                f.write(self._answer(line.strip()) + "\n")
                f.flush()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("host")
    parser.add_argument("--rtde-port", type=int, default=30004)
    parser.add_argument("--dashboard-port", type=int, default=29999)
    parser.add_argument("--version", default="5.11.1.108318", help="controller software version")
    parser.add_argument("--unlock-hold-s", type=float, default=5.0, help="a protective stop stays locked this long")
    parser.add_argument("--q0", default="0,-1.571,1.571,-1.571,-1.571,0", help="initial joint angles (rad)")
    args = parser.parse_args()
    version = tuple(int(x) for x in args.version.split("."))
    arm = Arm([float(x) for x in args.q0.split(",")])
    rtde = RTDEServer(args.host, args.rtde_port, arm, version)
    DashboardServer(args.host, args.dashboard_port, arm, f"URSoftware {args.version} (Mar 13 2022)")

    def physics() -> None:
        while True:
            arm.step(0.002)
            time.sleep(0.002)

    threading.Thread(target=physics, daemon=True).start()
    print("ready", flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "target":
            with arm.lock:
                arm.target = [float(x) for x in words[1:7]]
        elif words[0] in ("protective_stop", "emergency_stop"):
            with arm.lock:
                arm.safety_mode = SAFETY_PROTECTIVE_STOP if words[0] == "protective_stop" else SAFETY_ROBOT_EMERGENCY_STOP
                arm.unlock_allowed_at = time.monotonic() + args.unlock_hold_s
        elif words[0] == "drop":
            rtde.drop()
        elif words[0] == "log":
            print("log " + "|".join(arm.dashboard_log), flush=True)


if __name__ == "__main__":
    main()
