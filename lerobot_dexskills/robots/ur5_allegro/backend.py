"""What the `ur5_allegro` robot needs from a backend: joint angles and fingertip forces in,
joint position targets out. Everything else (kinematics, IK, safety, tactile filtering)
lives in the robot, so a hardware backend plugs in beside the simulated one unchanged."""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np


@dataclasses.dataclass
class BackendReading:
    """One synchronous reading, joints ordered `ARM_JOINTS + HAND_JOINTS`."""

    q: np.ndarray  # (22,) joint angles (rad)
    dq: np.ndarray  # (22,) joint velocities (rad/s)
    fingertip_force: np.ndarray  # (4, 3) force on each fingertip, in its fingertip frame (N)


class Ur5AllegroBackend(Protocol):
    """A driver for the arm, the hand and the four tactile fingertips."""

    name: str

    @property
    def is_connected(self) -> bool: ...

    def connect(self) -> None:
        """Open the connection (the simulator: build the scene)."""

    def read(self) -> BackendReading:
        """The latest joint and force measurements."""

    def command(self, q_target: np.ndarray) -> None:
        """Send joint position targets (22,) and return after one control period."""

    def disconnect(self) -> None:
        """Release the hardware or the simulator."""
