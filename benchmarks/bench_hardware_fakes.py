"""The hardware backend's timing against the protocol fakes (one process for the drivers,
one for the fake UR controller): servo-thread period jitter, end-to-end observation
latency (`get_observation`: RTDE receive + CAN hand + tactile + kinematics), and the hand
PD loop rate on the position broadcast. Prints a table; numbers depend on the machine
(the fakes share its CPUs) and say nothing of the real rig's network or CAN adapter."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5Allegro, UR5AllegroConfig
from lerobot_dexskills.robots.ur5_allegro.hardware.config import HardwareConfig
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.rig import FakeRig
from lerobot_dexskills.sim.kinematics import N_ARM


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the 20 Hz control run")
    parser.add_argument("--servo-hz", type=float, default=500.0, help="servo rate (500 e-Series, 125 CB3)")
    args = parser.parse_args()
    hardware = HardwareConfig(ur_servo_hz=args.servo_hz, allegro_stale_s=0.1, tactile_timeout_s=0.3)
    config = UR5AllegroConfig(id="bench", calibration_dir=Path(tempfile.mkdtemp()), ur5_host="127.0.0.1",
                              allegro_can_channel="fake", hardware=hardware)  # fmt: skip
    robot = UR5Allegro(config)
    rig = FakeRig(robot.kinematics.lower[N_ARM:], robot.kinematics.upper[N_ARM:], hardware)
    robot.backend = rig.backend()
    robot.connect(calibrate=True)
    arm, hand = robot.backend.arm, robot.backend.hand
    action = dict.fromkeys(ACTION_KEYS, 0.0)
    latencies, cycles0, t0 = [], hand.cycles, time.monotonic()
    ticks0 = len(arm.tick_times)
    steps = int(args.seconds * 20)
    for i in range(steps):
        start = time.perf_counter()
        robot.get_observation()
        latencies.append(time.perf_counter() - start)
        action["ee.delta.z"] = 0.004 * np.sin(2 * np.pi * i / 40)
        robot.send_action(action)
        time.sleep(max(0.0, start + 0.05 - time.perf_counter()))
    hand_rate = (hand.cycles - cycles0) / (time.monotonic() - t0)
    periods = np.diff(arm.tick_times[ticks0:]) * 1e3
    robot.disconnect()
    rig.close()
    lat = np.array(latencies) * 1e3
    rows = [
        (f"servo thread period (target {1e3 / args.servo_hz:.1f} ms)", np.percentile(periods, 50),
         np.percentile(periods, 99), periods.max()),
        ("get_observation latency", np.percentile(lat, 50), np.percentile(lat, 99), lat.max()),
    ]  # fmt: skip
    print(f"{'ms':<42} {'p50':>8} {'p99':>8} {'max':>8}")
    for name, p50, p99, worst in rows:
        print(f"{name:<42} {p50:8.3f} {p99:8.3f} {worst:8.3f}")
    print(f"hand PD loop: {hand_rate:.1f} Hz (broadcast every {hardware.allegro_period_ms} ms: "
          f"{1000 / hardware.allegro_period_ms:.1f} Hz), {hand.incomplete_cycles} incomplete cycles; "
          f"{steps} control steps at 20 Hz")  # fmt: skip


if __name__ == "__main__":
    main()
