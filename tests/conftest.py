"""Shared fixtures: the release location, one whole-release conversion per test session, and a
stand-in for it when the release is missing, so that the paths that only need *a* release
(training, checkpoints, resume, segment, evaluate, reproduce_table) always run. A line at the end
of the run says which tests read the real release."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from conversions.release import default_release_dir

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

REAL_RELEASE_FIXTURES = {"release", "converted"}
# The stand-in's long-horizon recordings {K: frames}: LH_4 is one of the README's test recordings
# (`evaluation.paper.TEST_RECORDINGS`), LH_9 is not, as on the real release.
SYNTHETIC_RECORDINGS = {4: 90, 9: 70}
_READS, _STANDS_IN = pytest.StashKey[set](), pytest.StashKey[set]()  # node ids of the tests that read it / its stand-in


def _real_release() -> Path | None:
    path = default_release_dir().resolve()
    return path if (path / "dataset").is_dir() else None


@pytest.fixture(scope="session")
def release() -> Path:
    path = _real_release()
    if path is None:
        pytest.skip(f"DexSkills release not found at {default_release_dir().resolve()}: set DEXSKILLS_DATA to the release folder")
    return path


def _convert(raw_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    from conversions.convert import convert

    return convert(raw_dir, tmp_path_factory.mktemp("converted") / "dexskills")


@pytest.fixture(scope="session")
def converted(release: Path, tmp_path_factory: pytest.TempPathFactory):
    """The whole release converted once (about 40 s); tests only read it."""
    return _convert(release, tmp_path_factory)


@pytest.fixture(scope="session")
def any_converted(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """`converted` where the release is present, else a synthetic release in its layout (every
    skill, two long-horizon recordings; `tests/release_factory.py`) converted the same way."""
    if _real_release() is not None:
        return request.getfixturevalue("converted")
    from lerobot_dexskills.skills import SKILLS
    from tests.release_factory import make_release

    raw = make_release(tmp_path_factory.mktemp("synthetic_release"), skills=tuple(s.name for s in SKILLS),
                       demos_per_skill=3, recordings=SYNTHETIC_RECORDINGS)  # fmt: skip
    return _convert(raw, tmp_path_factory)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    config.stash[_READS] = {item.nodeid for item in items if REAL_RELEASE_FIXTURES & set(item.fixturenames)}
    config.stash[_STANDS_IN] = {item.nodeid for item in items if "any_converted" in item.fixturenames}


_READS, _STANDS_IN = pytest.StashKey[set](), pytest.StashKey[set]()


def pytest_terminal_summary(terminalreporter, config: pytest.Config) -> None:
    """One line: how many tests read the real release, and what ran in its place without it."""
    reads, stands_in = config.stash.get(_READS, set()), config.stash.get(_STANDS_IN, set())
    ran = {r.nodeid for key in ("passed", "failed", "error") for r in terminalreporter.stats.get(key, []) if r.when == "call"}
    path = _real_release()
    if path is not None:
        terminalreporter.write_line(f"real DexSkills release at {path}: {len(ran & (reads | stands_in))} tests read it")
    else:
        terminalreporter.write_line(
            f"no DexSkills release at {default_release_dir().resolve()} (DEXSKILLS_DATA): {len(reads)} real-release tests "
            f"skipped; {len(ran & stands_in)} ran on a synthetic release instead")
