"""Outputs that could lose data: overlap with the release, races, signals, stale temporaries, modes.

Each case runs the real `dexskills convert` on a small synthetic release and checks that
the release and any existing folder are byte-for-byte intact and no temporary is left.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lerobot_dexskills.atomic_output import MARKER, STALE_AFTER_S, atomic_output
from lerobot_dexskills.cli import main
from tests.release_factory import make_release

CONVERT = [sys.executable, "-c", "import sys; from lerobot_dexskills.cli import main; sys.exit(main(sys.argv[1:]))", "convert"]


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if "dexskills" in p.name and p.name.startswith("."))


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("where", ["same", "inside", "parent"])
def test_overwrite_never_touches_the_release(where, tmp_path, capsys):
    raw = make_release(tmp_path / "site" / "raw")
    before = _digest(tmp_path / "site")
    output = {"same": raw, "inside": raw / "dataset", "parent": raw.parent}[where]
    assert main(["convert", "--raw-dir", str(raw), "--output", str(output), "--overwrite"]) == 2
    assert "overlaps the input" in _one_line_error(capsys)
    assert _digest(tmp_path / "site") == before
    assert _temporaries(output.parent) == []


def test_overlap_through_a_symlink_is_refused(tmp_path, capsys):
    raw = make_release(tmp_path / "raw")
    (tmp_path / "alias").symlink_to(raw)
    before = _digest(raw)
    assert main(["convert", "--raw-dir", str(raw), "--output", str(tmp_path / "alias" / "out")]) == 2
    assert "overlaps the input" in _one_line_error(capsys)
    assert _digest(raw) == before


def test_working_directory_is_never_replaced(tmp_path, capsys, monkeypatch):
    raw = make_release(tmp_path / "raw")
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    for output in (".", str(tmp_path)):
        assert main(["convert", "--raw-dir", str(raw), "--output", output, "--overwrite"]) == 2
        assert "working directory" in _one_line_error(capsys)
    assert (work / "notes.txt").read_text() == "mine" and _temporaries(tmp_path) == []


def test_overwrite_replaces_only_a_previous_output(tmp_path, capsys):
    raw = make_release(tmp_path / "raw")
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("years of work")
    assert main(["convert", "--raw-dir", str(raw), "--output", str(home), "--overwrite"]) == 2
    assert "not an output of dexskills" in _one_line_error(capsys)
    assert (home / "thesis.tex").read_text() == "years of work"

    out = tmp_path / "out"
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 0
    assert (out / MARKER).is_file() and (out / "primitives" / "meta" / "info.json").is_file()
    (out / "primitives" / "stale.txt").write_text("from the first run")
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out), "--overwrite"]) == 0
    assert not (out / "primitives" / "stale.txt").exists() and _temporaries(tmp_path) == []


def test_output_under_a_file_is_a_clear_error(tmp_path, capsys):
    raw = make_release(tmp_path / "raw")
    (tmp_path / "afile").write_text("x")
    assert main(["convert", "--raw-dir", str(raw), "--output", str(tmp_path / "afile" / "out")]) == 2
    err = _one_line_error(capsys)
    assert "afile is a file, not a folder" in err and "Errno" not in err


def test_folder_appearing_during_the_run_is_not_replaced(tmp_path, capsys, monkeypatch):
    """Another process creates the output while the release is read: it is kept, the new one discarded."""
    from conversions import convert as convert_module

    raw, out = make_release(tmp_path / "raw"), tmp_path / "out"
    real = convert_module.load_ground_truth

    def meanwhile(*args, **kwargs):
        out.mkdir()
        (out / "theirs.txt").write_text("someone else's")
        return real(*args, **kwargs)

    monkeypatch.setattr(convert_module, "load_ground_truth", meanwhile)
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 2
    assert "appeared while this command ran" in _one_line_error(capsys)
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"] and _temporaries(tmp_path) == []


def test_overwrite_keeps_a_folder_swapped_in_during_the_run(tmp_path, capsys, monkeypatch):
    from conversions import convert as convert_module

    raw, out = make_release(tmp_path / "raw"), tmp_path / "out"
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 0
    real = convert_module.load_ground_truth

    def swap(*args, **kwargs):
        out.rename(tmp_path / "moved")
        out.mkdir()
        (out / "theirs.txt").write_text("someone else's")
        return real(*args, **kwargs)

    monkeypatch.setattr(convert_module, "load_ground_truth", swap)
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out), "--overwrite"]) == 2
    assert "replaced by something else" in _one_line_error(capsys)
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"] and _temporaries(tmp_path) == []


def test_two_concurrent_converts(tmp_path):
    """Exactly one of two simultaneous converts to one output writes it; the other fails cleanly."""
    raw, out = make_release(tmp_path / "raw", demos_per_skill=4), tmp_path / "out"
    procs = [subprocess.Popen([*CONVERT, "--raw-dir", str(raw), "--output", str(out)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    loser = next(err for rc, err in results if rc == 2)
    assert ("another dexskills command is writing" in loser or "output exists" in loser
            or "appeared while" in loser) and "Traceback" not in loser, loser
    from lerobot.datasets import LeRobotDataset

    assert LeRobotDataset("local/dexskills_primitives", root=out / "primitives").meta.total_episodes == 8
    assert _temporaries(tmp_path) == []


def test_a_held_lock_refuses_a_second_writer(tmp_path, capsys):
    raw, out = make_release(tmp_path / "raw"), tmp_path / "out"
    with atomic_output(out, [raw]) as root:
        root.mkdir()
        assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 2
        assert "another dexskills command is writing" in _one_line_error(capsys)
    assert (out / MARKER).is_file() and _temporaries(tmp_path) == []


def _wait_for_staging(folder: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while not any(".dexskills-tmp-" in p.name for p in folder.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, "convert never started staging"
        time.sleep(0.01)


def test_sigterm_cleans_up_and_sigkill_leftovers_are_swept(tmp_path):
    raw, out = make_release(tmp_path / "raw", demos_per_skill=6), tmp_path / "out"
    proc = subprocess.Popen([*CONVERT, "--raw-dir", str(raw), "--output", str(out)], stderr=subprocess.PIPE, text=True)
    _wait_for_staging(tmp_path, proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) != 0
    assert not out.exists() and _temporaries(tmp_path) == []

    proc = subprocess.Popen([*CONVERT, "--raw-dir", str(raw), "--output", str(out)], stderr=subprocess.PIPE, text=True)
    _wait_for_staging(tmp_path, proc)
    proc.kill()
    proc.wait(timeout=60)
    left = _temporaries(tmp_path)
    assert any(".dexskills-tmp-" in n for n in left) and not out.exists()  # SIGKILL cannot be caught
    old = time.time() - STALE_AFTER_S - 5
    for name in left:
        os.utime(tmp_path / name, (old, old))
    (tmp_path / ".other.dexskills-tmp-1-abcd").mkdir()  # another output's temporary: not ours to sweep
    os.utime(tmp_path / ".other.dexskills-tmp-1-abcd", (old, old))
    assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 0
    assert _temporaries(tmp_path) == [".other.dexskills-tmp-1-abcd"]


def test_output_has_the_umask_mode(tmp_path):
    raw, out = make_release(tmp_path / "raw"), tmp_path / "out"
    previous = os.umask(0o022)
    try:
        assert main(["convert", "--raw-dir", str(raw), "--output", str(out)]) == 0
    finally:
        os.umask(previous)
    assert (out.stat().st_mode & 0o777) == 0o755
    assert ((out / "primitives").stat().st_mode & 0o777) == 0o755


def test_read_only_output_fails_before_the_release_is_read(tmp_path):
    """On a read-only filesystem (a read-only bind mount in a private mount namespace) the error
    comes at once, from the output check, not after the whole release was read."""
    raw = make_release(tmp_path / "raw")
    (tmp_path / "src").mkdir()
    (tmp_path / "ro").mkdir()
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"no private mount namespace here (unshare -m: {probe.stderr.decode().strip()})")
    script = (f"mount --bind {tmp_path / 'src'} {tmp_path / 'ro'} && mount -o remount,bind,ro {tmp_path / 'ro'} && "
              f"exec {' '.join(CONVERT[:2])} {CONVERT[2]!r} convert --raw-dir {raw} --output {tmp_path / 'ro' / 'out'}")
    run = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=120)
    err = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(err) == 1 and "is not writable" in err[0], run.stderr
    assert list((tmp_path / "src").iterdir()) == []
