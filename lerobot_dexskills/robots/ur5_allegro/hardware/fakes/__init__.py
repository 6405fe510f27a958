"""Protocol fakes of the rig's devices, for tests, benchmarks and dry runs without hardware.

Each speaks the device's wire protocol (RTDE v2 and the Dashboard server over TCP, the
Allegro v4 CAN frames on python-can's `virtual` bus, Xela-style websocket JSON, a serial
line stream) with a simple physical model behind it, and can inject the faults the
drivers must survive.
"""
