"""Tactile sources against a local websocket server and pyserial's `loop://`, and the
calibration the robot keeps in `calibration_dir/{id}.json`."""

import time

import numpy as np
import pytest

from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.tactile_servers import FakeSerialSensor, FakeXelaServer
from lerobot_dexskills.robots.ur5_allegro.hardware.tactile_sources import (
    SerialTactileSource,
    TactileCalibration,
    XelaWebsocketSource,
    parse_serial_line,
    parse_xela_frame,
)

FORCES = np.arange(12, dtype=float).reshape(4, 3) / 10


def wait_until_reads(source, expected, timeout=1.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        raw, _ = source.read()
        if np.allclose(raw, expected, atol=1e-3):
            return raw
        time.sleep(0.005)
    return source.read()[0]


@pytest.mark.parametrize("calibrated", [True, False])
def test_xela_websocket(calibrated):
    server = FakeXelaServer(calibrated=calibrated)
    server.forces = FORCES * 1000 if not calibrated else FORCES  # raw frames carry integer counts
    source = XelaWebsocketSource(server.url, timeout_s=0.3)
    try:
        source.connect()
        expected = server.forces + (0 if calibrated else 4 * 0x8000)  # 4 taxels, each offset 0x8000
        np.testing.assert_allclose(wait_until_reads(source, expected), expected, atol=1e-3)
        server.paused = True  # the stream stalls: a fault after the timeout, not stale data
        time.sleep(0.4)
        with pytest.raises(HardwareFault, match="no new frame"):
            source.read()
    finally:
        source.disconnect()
        server.close()


def test_xela_connection_dropped_is_a_fault():
    server = FakeXelaServer()
    source = XelaWebsocketSource(server.url, timeout_s=0.3)
    try:
        source.connect()
        server.drop()
        time.sleep(0.1)
        with pytest.raises(HardwareFault, match="stream ended"):
            source.read()
    finally:
        source.disconnect()
        server.close()


def test_xela_frame_errors():
    assert parse_xela_frame('{"type": "welcome"}', ("1",)) is None
    with pytest.raises(ValueError, match="no sensor '2'"):
        parse_xela_frame('{"type": "routine", "1": {"taxels": 1, "data": "0,0,0", "calibrated": null}}', ("1", "2"))
    with pytest.raises(ValueError, match="header says"):
        parse_xela_frame('{"type": "routine", "1": {"taxels": 2, "data": "0,0,0", "calibrated": null}}', ("1",))


def test_serial_loop():
    source = SerialTactileSource("loop://", timeout_s=0.3)
    source._open()  # the fake writes into the same loop port the source then reads
    port = source.port
    source._open = lambda: None
    sensor = FakeSerialSensor(port)
    sensor.forces = FORCES
    try:
        source.connect()
        np.testing.assert_allclose(wait_until_reads(source, FORCES), FORCES, atol=1e-4)
        sensor.paused = True
        time.sleep(0.4)
        with pytest.raises(HardwareFault, match="no new frame"):
            source.read()
    finally:
        sensor.close()
        source.disconnect()
    assert parse_serial_line(b"1 2 3\n") is None and parse_serial_line(b"") is None
    assert parse_serial_line(b"0,1,2,3,4,5,6,7,8,9,10,11\n").shape == (4, 3)


def test_calibration_round_trip_and_apply():
    cal = TactileCalibration()
    cal.offsets[:] = 1.0
    cal.matrices[2] = np.diag([2.0, 2.0, 0.5])
    again = TactileCalibration.from_json(cal.to_json())
    raw = np.ones((4, 3)) * 3
    np.testing.assert_allclose(again.apply(raw)[2], [4.0, 4.0, 1.0])
    np.testing.assert_allclose(again.apply(raw)[0], [2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="offsets"):
        TactileCalibration.from_json({"offsets": [[0, 0, 0]], "matrices": cal.to_json()["matrices"]})
