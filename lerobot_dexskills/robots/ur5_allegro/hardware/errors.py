"""The one error a hardware fault raises."""

from __future__ import annotations


class HardwareFault(RuntimeError):
    """A device stopped being safe to drive (protective stop, lost or bad data, ...).

    Raised by the first call after the fault and by every call after it until
    `disconnect()`: by then the arm has stopped streaming and the hand's torque is off.
    """
