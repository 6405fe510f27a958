"""`haption_virtuose`: the paper's leader devices, a Haption Virtuose 6D (arm) and an HGlove
(hand), through Haption's proprietary C SDK (VirtuoseAPI) loaded lazily with ctypes.

UNTESTED WITHOUT THE DEVICES: written against the VirtuoseAPI calls `virtOpen`, `virtClose`,
`virtGetPosition` (x, y, z, qx, qy, qz, qw), `virtGetDeadMan`, `virtGetArticularPosition` and
`virtSetArticularForce`; the devices' command type, indexing mode and power are left as
Haption's tools set them. Only the missing-SDK error is tested here.

- Arm: while the dead-man switch is held, each step's handle motion (`mapping.pose_delta`,
  scaled) is the flange increment; released, the robot holds (a clutch).
- Hand: each glove finger's flexion change (sum over its joints) moves its robot fingertip(s)
  along the closing direction of `mapping.CLOSING`: index -> finger0, middle -> finger1 and
  finger2, thumb -> finger3.
- `send_feedback`: each robot fingertip's force norm, scaled, on its glove finger's joints.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

import numpy as np
from lerobot_dexskills.teleoperators.base import Ur5AllegroTeleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dexskills.layout import FINGERS, XYZ
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.teleoperators.haption_virtuose.config_haption_virtuose import HaptionVirtuoseConfig
from lerobot_dexskills.teleoperators.mapping import CLOSING, pose_delta

logger = logging.getLogger(__name__)

GLOVE_FINGER_OF_TIP = (1, 2, 2, 0)  # robot fingertip -> glove finger (thumb 0, index 1, middle 2)
FORCE_KEYS = [f"{f}.force.{a}" for f in FINGERS for a in XYZ]


def load_sdk(library: str | None) -> ctypes.CDLL:
    """Haption's VirtuoseAPI, with the signatures used here; ImportError when it is absent."""
    path = library or ctypes.util.find_library("virtuose")
    if path is None:
        raise ImportError("haption_virtuose needs Haption's VirtuoseAPI library (proprietary, shipped with the "
                          "devices): none found by the loader; pass --teleop.sdk_library=/path/to/libvirtuose.so")  # fmt: skip
    try:
        sdk = ctypes.CDLL(path)
    except OSError as e:
        raise ImportError(f"haption_virtuose cannot load the VirtuoseAPI library {path!r}: {e}") from e
    floats, ctx = ctypes.POINTER(ctypes.c_float), ctypes.c_void_p
    sdk.virtOpen.restype, sdk.virtOpen.argtypes = ctx, [ctypes.c_char_p]
    sdk.virtClose.argtypes = [ctx]
    sdk.virtGetPosition.argtypes = [ctx, floats]
    sdk.virtGetDeadMan.argtypes = [ctx, ctypes.POINTER(ctypes.c_int)]
    sdk.virtGetArticularPosition.argtypes = [ctx, floats]
    sdk.virtSetArticularForce.argtypes = [ctx, floats]
    return sdk


class HaptionVirtuose(Ur5AllegroTeleoperator):
    """Virtuose 6D + HGlove leader (see module docstring)."""

    config_class = HaptionVirtuoseConfig
    name = "haption_virtuose"

    def __init__(self, config: HaptionVirtuoseConfig):
        super().__init__(config)
        self.config = config
        self._sdk: ctypes.CDLL | None = None
        self._arm = self._glove = None
        self._pose: np.ndarray | None = None
        self._flexion: np.ndarray | None = None

    @property
    def feedback_features(self) -> dict[str, type]:
        return dict.fromkeys(FORCE_KEYS, float) if self.config.glove_address else {}

    @property
    def is_connected(self) -> bool:
        return self._arm is not None

    def calibrate(self) -> None:
        """Nothing: the Virtuose and HGlove calibrate at power-on (command type and indexing are
        set with Haption's tools)."""

    def _open(self, address: str) -> int:
        handle = self._sdk.virtOpen(address.encode())
        if not handle:
            raise ConnectionError(f"haption_virtuose: virtOpen({address!r}) failed (is the device on and reachable?)")
        return handle

    def connect(self, calibrate: bool = True) -> None:
        if self.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self._sdk = load_sdk(self.config.sdk_library)
        self._arm = self._open(self.config.arm_address)
        if self.config.glove_address:
            self._glove = self._open(self.config.glove_address)
        self._pose, self._flexion = self._read_pose(), self._read_flexion()

    def _read_pose(self) -> np.ndarray:
        buf = (ctypes.c_float * 7)()
        self._sdk.virtGetPosition(self._arm, buf)
        return np.array(buf, dtype=float)

    def _read_flexion(self) -> np.ndarray | None:
        """Summed joint angles of the glove's thumb, index and middle (3,)."""
        if self._glove is None:
            return None
        n = self.config.glove_joints_per_finger
        buf = (ctypes.c_float * (3 * n))()
        self._sdk.virtGetArticularPosition(self._glove, buf)
        return np.array(buf, dtype=float).reshape(3, n).sum(axis=1)

    def get_action(self) -> dict[str, float]:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected: call `connect()` first")
        pose, held = self._read_pose(), ctypes.c_int(0)
        self._sdk.virtGetDeadMan(self._arm, ctypes.byref(held))
        ee = pose_delta(self._pose, pose) * self.config.motion_scale if held.value else np.zeros(6)
        self._pose = pose
        tips = np.zeros((4, 3))
        flexion = self._read_flexion()
        if flexion is not None:
            closing = (flexion - self._flexion)[list(GLOVE_FINGER_OF_TIP)] * self.config.fingertip_m_per_rad
            tips = closing[:, None] * CLOSING
            self._flexion = flexion
        return dict(zip(ACTION_KEYS, np.concatenate([ee, tips.ravel()]).tolist(), strict=True))

    def send_feedback(self, feedback: dict[str, float]) -> None:
        """The robot fingertips' force norms on the glove fingers (the strongest of the
        fingertips a glove finger drives), spread over its joints."""
        if self._glove is None:
            return
        forces = np.linalg.norm(np.array([feedback[k] for k in FORCE_KEYS]).reshape(4, 3), axis=1)
        per_finger = np.zeros(3)
        np.maximum.at(per_finger, list(GLOVE_FINGER_OF_TIP), forces)
        n = self.config.glove_joints_per_finger
        torques = np.repeat(per_finger * self.config.force_scale / n, n)
        self._sdk.virtSetArticularForce(self._glove, (ctypes.c_float * len(torques))(*torques))

    def disconnect(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        for handle in (self._glove, self._arm):
            if handle is not None:
                self._sdk.virtClose(handle)
        self._arm = self._glove = None
