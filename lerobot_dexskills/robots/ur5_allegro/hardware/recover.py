"""`dexskills ur-recover`: bring a UR out of a protective stop, by an operator's explicit
command only (the drivers never recover by themselves).

Steps, as on the teach pendant: read the safety status (an emergency stop must first be
released on the button: refused here), close the safety popup, wait until the stop is at
least 5 s old (the controller refuses earlier unlocks), unlock the protective stop,
re-upload the RTDE control script. Reconnect the robot afterwards.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault

logger = logging.getLogger(__name__)

UNLOCK_HOLD_S = 5.0  # the controller refuses to unlock a protective stop younger than this


def recover(host: str, dashboard: Callable[[str], Any], control: Callable[[str], Any], *,
            hold_s: float = UNLOCK_HOLD_S, sleep: Callable[[float], None] = time.sleep) -> list[str]:  # fmt: skip
    """Run the recovery on `host`; returns what was done, one line per step."""
    done = []
    client = dashboard(host)
    try:
        status = client.safetystatus()
        done.append(status)
        if "EMERGENCY" in status:
            raise HardwareFault(f"UR at {host} is emergency stopped: release the emergency stop button, then "
                                "run ur-recover again")  # fmt: skip
        client.closeSafetyPopup()
        done.append("closed the safety popup")
        if "PROTECTIVE_STOP" in status:
            sleep(hold_s)
            try:
                client.unlockProtectiveStop()
            except RuntimeError as exc:
                raise HardwareFault(f"UR at {host}: {exc}") from exc
            done.append("unlocked the protective stop")
    finally:
        client.disconnect()
    interface = control(host)
    try:
        if not interface.reuploadScript():
            raise HardwareFault(f"UR at {host}: the RTDE control script could not be re-uploaded")
        done.append("re-uploaded the RTDE control script")
    finally:
        interface.disconnect()
    return done
