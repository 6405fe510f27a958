"""The four 3-axis fingertip sensors: one interface, two transports, one calibration.

A `TactileSource` yields raw 3-axis readings (4, 3) with a monotonic timestamp, read in
a background thread; `TactileCalibration` turns them into newtons (per-sensor zero offset
and raw->N matrix, stored in the robot's calibration file). The mapping onto the
release's tactile scale is `tactile.TactileFilter`, the simulator's.

- `XelaWebsocketSource`: a Xela-style server's JSON frames, `{"type": "routine",
  "1": {"taxels": n, "data": "hex,hex,...", "calibrated": [[fx, fy, fz], ...] | null}, ...}`;
  a sensor's reading is the sum over its taxels (calibrated newtons when present, else
  the raw counts).
- `SerialTactileSource`: a line per sample of 12 numbers (finger0 x y z ... finger3 x y z),
  separated by spaces or commas, from any pyserial URL or port.
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import json
import logging
import threading
import time
from typing import Protocol

import numpy as np

from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault

logger = logging.getLogger(__name__)


@dataclasses.dataclass
class TactileCalibration:
    """raw -> N per sensor: force = matrix @ (raw - offset)."""

    offsets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((4, 3)))
    matrices: np.ndarray = dataclasses.field(default_factory=lambda: np.tile(np.eye(3), (4, 1, 1)))

    def apply(self, raw: np.ndarray) -> np.ndarray:
        return np.einsum("kij,kj->ki", self.matrices, raw - self.offsets)

    def to_json(self) -> dict:
        return {"offsets": self.offsets.tolist(), "matrices": self.matrices.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> TactileCalibration:
        offsets, matrices = np.array(data["offsets"], float), np.array(data["matrices"], float)
        if offsets.shape != (4, 3) or matrices.shape != (4, 3, 3):
            raise ValueError(f"tactile calibration needs offsets (4, 3) and matrices (4, 3, 3), got "
                             f"{offsets.shape} and {matrices.shape}")  # fmt: skip
        return cls(offsets, matrices)


class TactileSource(Protocol):
    @property
    def is_connected(self) -> bool: ...

    def connect(self) -> None: ...

    timeout_s: float  # no new frame for this long is a fault

    def read(self) -> tuple[np.ndarray, float]:
        """The latest raw reading (4, 3) and its `time.monotonic()` stamp."""

    def age(self) -> float:
        """Seconds since the latest frame (inf before the first); never a fault."""

    def disconnect(self) -> None: ...


class _ThreadedSource(abc.ABC):
    """The shared part: a reader thread keeps the latest sample; `read` checks its age."""

    name = "tactile"

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self._latest: tuple[np.ndarray, float] | None = None
        self._fault: HardwareFault | None = None
        self._running = False
        self._thread: threading.Thread | None = None
        self.samples = 0

    @abc.abstractmethod
    def _open(self) -> None:
        """Open the transport."""

    @abc.abstractmethod
    def _next(self) -> np.ndarray | None:
        """One raw sample (None: nothing yet, try again)."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Close the transport (unblocks `_next`)."""

    @property
    def is_connected(self) -> bool:
        return self._running

    def connect(self) -> None:
        try:
            self._open()
        except (OSError, ValueError) as exc:
            raise HardwareFault(f"{self.name}: cannot connect ({exc})") from exc
        self._running = True
        self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + max(1.0, 10 * self.timeout_s)
        while self._latest is None and self._fault is None and time.monotonic() < deadline:
            time.sleep(0.001)
        if self._latest is None:
            self.disconnect()
            raise self._fault or HardwareFault(f"{self.name}: no data within {deadline:.1f} s of connecting")

    def _loop(self) -> None:
        while self._running:
            try:
                raw = self._next()
            except Exception as exc:  # noqa: BLE001  any transport error ends the stream
                if self._running:
                    self._fault = HardwareFault(f"{self.name}: stream ended ({type(exc).__name__}: {exc})")
                return
            if raw is not None:
                self._latest = (raw, time.monotonic())
                self.samples += 1

    def age(self) -> float:
        latest = self._latest
        return float("inf") if latest is None else time.monotonic() - latest[1]

    def read(self) -> tuple[np.ndarray, float]:
        if self._fault is not None:
            raise self._fault
        raw, stamp = self._latest
        age = time.monotonic() - stamp
        if age > self.timeout_s:
            raise HardwareFault(f"{self.name}: no new frame for {1e3 * age:.0f} ms "
                                f"(limit {1e3 * self.timeout_s:.0f} ms)")  # fmt: skip
        return raw.copy(), stamp

    def disconnect(self) -> None:
        self._running = False
        try:
            self._close()
        except OSError:
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None


def parse_xela_frame(text: str, sensor_ids: tuple[str, ...]) -> np.ndarray | None:
    """A Xela-style JSON frame -> raw readings (4, 3); None for frames that are not data."""
    frame = json.loads(text)
    if frame.get("type") != "routine":
        return None
    out = np.empty((len(sensor_ids), 3))
    for k, sid in enumerate(sensor_ids):
        sensor = frame.get(sid)
        if sensor is None:
            raise ValueError(f"Xela frame has no sensor {sid!r} (has {sorted(k for k in frame if k != 'type')})")
        if sensor.get("calibrated") is not None:
            taxels = np.array(sensor["calibrated"], float).reshape(-1, 3)
        else:
            taxels = np.array([int(v, 16) for v in sensor["data"].split(",")], float).reshape(-1, 3)
        if len(taxels) != int(sensor.get("taxels", len(taxels))):
            raise ValueError(f"Xela sensor {sid}: {len(taxels)} taxels, header says {sensor['taxels']}")
        out[k] = taxels.sum(axis=0)
    return out


class XelaWebsocketSource(_ThreadedSource):
    name = "Xela tactile websocket"

    def __init__(self, url: str, sensor_ids: tuple[str, ...] = ("1", "2", "3", "4"), timeout_s: float = 0.1):
        super().__init__(timeout_s)
        self.url, self.sensor_ids = url, tuple(sensor_ids)
        self._ws = None
        self._stack = contextlib.ExitStack()

    def _open(self) -> None:
        from websockets.sync.client import connect

        self._ws = self._stack.enter_context(connect(self.url, open_timeout=2.0))

    def _next(self) -> np.ndarray | None:
        try:
            return parse_xela_frame(self._ws.recv(timeout=self.timeout_s), self.sensor_ids)
        except TimeoutError:
            return None

    def _close(self) -> None:
        self._stack.close()


def parse_serial_line(line: bytes) -> np.ndarray | None:
    """b"x y z ... (12 numbers)" -> (4, 3); None for a blank or partial line."""
    fields = line.decode("ascii", "replace").replace(",", " ").split()
    if len(fields) != 12:
        return None
    return np.array([float(v) for v in fields]).reshape(4, 3)


class SerialTactileSource(_ThreadedSource):
    name = "serial tactile stream"

    def __init__(self, url: str, baudrate: int = 115200, timeout_s: float = 0.1):
        super().__init__(timeout_s)
        self.url, self.baudrate = url, baudrate
        self.port = None

    def _open(self) -> None:
        import serial

        self.port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=self.timeout_s)

    def _next(self) -> np.ndarray | None:
        return parse_serial_line(self.port.readline())

    def _close(self) -> None:
        if self.port is not None:
            self.port.close()
