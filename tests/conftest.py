"""Shared fixtures: the release location, and one whole-release conversion per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from conversions.release import default_release_dir

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def release() -> Path:
    path = default_release_dir().resolve()
    if not (path / "dataset").is_dir():
        pytest.skip(f"DexSkills release not found at {path}: set DEXSKILLS_DATA to the release folder")
    return path


@pytest.fixture(scope="session")
def converted(release: Path, tmp_path_factory: pytest.TempPathFactory):
    """The whole release converted once (about 40 s); tests only read it."""
    from conversions.convert import convert

    output = tmp_path_factory.mktemp("converted") / "dexskills"
    result = convert(release, output)
    return result
