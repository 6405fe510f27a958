"""Shared fixtures: the release location, and one whole-release conversion per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


def release_dir() -> Path:
    return Path(os.environ.get("DEXSKILLS_DATA", REPO / ".." / "shared" / "dexskills")).resolve()


@pytest.fixture(scope="session")
def release() -> Path:
    path = release_dir()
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
