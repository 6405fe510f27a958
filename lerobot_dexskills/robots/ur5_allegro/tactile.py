"""From fingertip forces to the release's tactile signals, for every backend.

The real magnetic sensors report a 3-axis force; DexSkills records a low-pass filtered
tactile norm on the scale [0.0293, 1] (0.0293 being the no-contact floor) and a 0/1
contact flag. The rules, applied once per control step:

- filter:  y <- y + alpha (|F| - y), a first-order low-pass with cutoff `cutoff_hz`,
           alpha = 1 - exp(-2 pi cutoff_hz / fps);
- scale:   tactile_norm = 0.0293 + (1 - 0.0293) * min(y / saturation_n, 1), i.e. linear
           from the floor at 0 N to 1 at `saturation_n` newtons, saturating above;
- contact: contact = 1 when y >= contact_threshold_n, else 0.
"""

from __future__ import annotations

import math

import numpy as np

TACTILE_FLOOR = 0.0293  # the release's no-contact tactile norm


class TactileFilter:
    """Per-fingertip low-pass filter, scale mapping and contact threshold (stateful)."""

    def __init__(self, fps: int, cutoff_hz: float, saturation_n: float, contact_threshold_n: float):
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz / fps)
        self.saturation_n = saturation_n
        self.contact_threshold_n = contact_threshold_n
        self.filtered_n = np.zeros(4)

    def reset(self) -> None:
        self.filtered_n[:] = 0.0

    def update(self, forces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter one reading of forces (4, 3) N; returns (tactile_norm (4,), contact (4,))."""
        self.filtered_n += self.alpha * (np.linalg.norm(forces, axis=1) - self.filtered_n)
        norm = TACTILE_FLOOR + (1.0 - TACTILE_FLOOR) * np.minimum(self.filtered_n / self.saturation_n, 1.0)
        return norm, (self.filtered_n >= self.contact_threshold_n).astype(float)
