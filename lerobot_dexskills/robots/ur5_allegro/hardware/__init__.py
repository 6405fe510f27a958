"""The real rig behind `ur5_allegro` (`backend=hardware`): one driver module per device
(`arm_rtde`, `allegro_can` + `allegro_codec`, `tactile_sources`), composed by `backend`;
`fakes/` speaks each device's protocol for tests and benchmarks. Needs the `hardware`
extra (ur-rtde, python-can, pyserial, websockets)."""
