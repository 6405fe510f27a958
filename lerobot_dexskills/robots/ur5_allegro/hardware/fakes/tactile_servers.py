"""Fake tactile transports: a Xela-style websocket server and a serial line writer."""

from __future__ import annotations

import json
import threading
import time

import numpy as np

TAXELS = 4  # per fingertip in the fake (a reading is their sum)


def xela_frame(forces: np.ndarray, sensor_ids: tuple[str, ...], calibrated: bool) -> str:
    """One JSON frame; raw frames carry hex counts (forces spread over the taxels, offset by 0x8000)."""
    frame: dict = {"type": "routine", "time": time.time()}
    for sid, force in zip(sensor_ids, forces, strict=True):
        taxels = np.tile(np.asarray(force) / TAXELS, (TAXELS, 1))
        sensor = {"taxels": TAXELS, "model": "fake-uSPr", "calibrated": taxels.tolist() if calibrated else None}
        counts = np.round(taxels + 0x8000).astype(int).ravel()
        sensor["data"] = ",".join(f"{c:04X}" for c in counts)
        frame[sid] = sensor
    return json.dumps(frame)


class FakeXelaServer:
    """Streams frames of `forces` (4, 3) at `hz` to every client; `paused` stops sending
    (a stalled stream), `drop()` closes the connections."""

    def __init__(self, host: str = "127.0.0.1", hz: float = 100.0, calibrated: bool = True,
                 sensor_ids: tuple[str, ...] = ("1", "2", "3", "4")):  # fmt: skip
        from websockets.sync.server import serve

        self.forces = np.zeros((4, 3))
        self.hz, self.calibrated, self.sensor_ids = hz, calibrated, sensor_ids
        self.paused = False
        self._closed = False
        self._clients: list = []
        self._server = serve(self._handler, host, 0)
        self.url = f"ws://{host}:{self._server.socket.getsockname()[1]}"
        threading.Thread(target=self._server.serve_forever, daemon=True).start()

    def _handler(self, ws) -> None:
        self._clients.append(ws)
        period, next_t = 1.0 / self.hz, time.monotonic()
        try:
            while not self._closed:
                if not self.paused:
                    ws.send(xela_frame(self.forces, self.sensor_ids, self.calibrated))
                next_t += period
                time.sleep(max(0.0, next_t - time.monotonic()))
        except Exception:  # noqa: BLE001  the client went away or was dropped
            return

    def drop(self) -> None:
        for ws in self._clients:
            ws.close()

    def close(self) -> None:
        self._closed = True
        self.drop()
        self._server.shutdown()


class FakeSerialSensor:
    """Writes a line of 12 numbers at `hz` into a pyserial port (e.g. the `loop://` port
    a `SerialTactileSource` reads); `paused` stops the stream."""

    def __init__(self, port, hz: float = 100.0):
        self.port, self.hz = port, hz
        self.forces = np.zeros((4, 3))
        self.paused = False
        self._running = True
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running:
            if not self.paused:
                self.port.write((" ".join(f"{v:.5f}" for v in self.forces.ravel()) + "\n").encode())
            time.sleep(1.0 / self.hz)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
