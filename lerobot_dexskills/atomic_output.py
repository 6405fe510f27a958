"""Atomic output folders: a command writes into a staging folder that is renamed into place
only when everything succeeded, so nothing half-written is ever seen and nothing a user
had is lost.

The one mechanism behind every command that writes a folder (`convert`, `record`, ...;
`output_files` for commands that add files to a shared folder, `segment` and `evaluate`):

- refused before anything is read: an output that overlaps an input (equal, inside it or
  holding it), the working directory or a folder holding it, a filesystem root, a path
  under a regular file, an existing output without `overwrite`, and, with `overwrite`,
  an existing folder that is not a previous output of this tool (nor empty);
- one writer per output: an exclusive `flock` on `.NAME.dexskills.lock` beside it, taken
  without waiting (a second concurrent command fails at once with a clear error; the
  kernel drops the lock when its process dies, even by SIGKILL);
- the final rename never replaces what was not checked: with nothing at the output at the
  start it is `renameat2(RENAME_NOREPLACE)` (a folder that appeared meanwhile is an
  error), and `overwrite` replaces only the very folder (device and inode) checked at the
  start, moved aside and deleted only once the new output is in place;
- the output is written at `.NAME.dexskills-tmp-PID-RAND/NAME` (a folder of its own, so
  tools that create their root, like `LeRobotDataset.create`, can); temporaries are named
  `.NAME.dexskills-tmp-PID-RAND` / `.NAME.dexskills-old-PID-RAND` and removed on every exit path, SIGTERM and SIGHUP included; those a killed run left
  are swept by the next run on the same output (its own names only, under the lock,
  older than `STALE_AFTER_S`);
- folders get the umask's mode (as `mkdir` would), not `mkdtemp`'s 0700.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import os
import secrets
import shutil
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

MARKER = ".dexskills_output.json"  # written in every output root: what `overwrite` may replace
STALE_AFTER_S = 60.0  # a temporary this old, of an output nobody holds the lock on, is a killed run's
_TMP, _OLD = "dexskills-tmp", "dexskills-old"
_RENAME_NOREPLACE, _AT_FDCWD = 1, -100


class OutputError(ValueError):
    """An output path that cannot be written safely; the message names it and says why."""


def _resolve(path: Path) -> Path:
    return Path(os.path.realpath(os.path.abspath(path)))


def _within(inner: Path, outer: Path) -> bool:
    """Whether `inner` is `outer` or inside it (both resolved), also across bind mounts."""
    if inner == outer or outer in inner.parents:
        return True
    with contextlib.suppress(OSError):
        for p in (inner, *inner.parents):
            if p.exists() and outer.exists() and os.path.samefile(p, outer):
                return True
    return False


def check_overlap(output: Path | str, inputs: Sequence[Path | str] = ()) -> Path:
    """Refuse an output that is a filesystem root, overlaps an input (equal, inside it or
    holding it) or lies under a regular file; return it resolved."""
    out = _resolve(Path(output))
    if out.parent == out:
        raise OutputError(f"{output}: a filesystem root cannot be an output folder")
    for given in inputs:
        src = _resolve(Path(given))
        if _within(out, src) or _within(src, out):
            how = "the same folder" if out == src else "inside it" if _within(out, src) else "it holds the input"
            raise OutputError(f"{output}: the output overlaps the input {given} ({how}); choose a folder outside it")
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                raise OutputError(f"{output}: {p} is a file, not a folder; the output must be a folder under a folder")
            break
    return out


def check_output(output: Path, inputs: Sequence[Path] = (), *, overwrite: bool = False) -> Path:
    """Refuse an output folder that cannot be written safely (see module docstring); return it resolved."""
    out = _resolve(output)
    cwd = _resolve(Path.cwd())
    if out.parent != out and _within(cwd, out):
        raise OutputError(f"{output}: the output would replace the working directory {cwd} (or a folder holding it); choose a new folder")
    check_overlap(out, inputs)
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise FileExistsError(f"{output}: output exists; pass --overwrite to replace it")
        if not _previous_output(out):
            raise OutputError(f"{output}: exists and is not an output of dexskills (no {MARKER}); --overwrite replaces only "
                              "a previous output or an empty folder, so move it away yourself")
    return out


def _previous_output(folder: Path) -> bool:
    """An output of this tool (its marker), a LeRobot dataset, a folder of them, or an empty folder."""
    entries = list(folder.iterdir())
    children = [c for c in entries if not c.name.startswith(".")]
    return (not entries or (folder / MARKER).is_file() or (folder / "meta" / "info.json").is_file()
            or (bool(children) and all((c / "meta" / "info.json").is_file() for c in children)))


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino


def _rename_noreplace(src: Path, dst: Path) -> None:
    """Rename `src` to `dst`, failing with FileExistsError if `dst` exists (Linux renameat2;
    elsewhere a check then a rename, which only ever replaces an empty folder)."""
    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err == errno.EEXIST:
            raise FileExistsError(f"{dst}: appeared while this command ran; nothing was replaced (the new output was discarded)")
        if err not in (errno.EINVAL, errno.ENOSYS):  # not supported by this filesystem: fall back
            raise OSError(err, os.strerror(err), str(dst))
    if os.path.lexists(dst):
        raise FileExistsError(f"{dst}: appeared while this command ran; nothing was replaced (the new output was discarded)")
    os.rename(src, dst)


@contextlib.contextmanager
def _lock(out: Path) -> Iterator[None]:
    path = out.parent / f".{out.name}.dexskills.lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(f"{out}: another dexskills command is writing this output now (lock {path}); wait for it to finish") from None
        if _identity(path) == (os.fstat(fd).st_dev, os.fstat(fd).st_ino):
            break  # the file we locked is still the lock file (not one a finishing run just removed)
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


def _sweep(out: Path) -> None:
    """Remove temporaries of killed runs on this output (caller holds its lock)."""
    now = time.time()
    for kind in (_TMP, _OLD):
        for p in out.parent.glob(f".{out.name}.{kind}-*"):
            with contextlib.suppress(OSError):
                if now - os.lstat(p).st_mtime > STALE_AFTER_S:
                    shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()


def _new_dir(out: Path, kind: str) -> Path:
    path = out.parent / f".{out.name}.{kind}-{os.getpid()}-{secrets.token_hex(4)}"
    path.mkdir()  # mode 0o777 & ~umask, as any folder the user creates
    return path


@contextlib.contextmanager
def _signals_raise() -> Iterator[None]:
    """SIGTERM / SIGHUP raise SystemExit inside the block, so cleanup runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _exit(signum, _frame):
        raise SystemExit(128 + signum)

    previous = {s: signal.signal(s, _exit) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def _writer(out: Path, output: Path | str) -> Iterator[None]:
    """The parent folder made and checked writable, this output's lock held, signals raising."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{output}: cannot create its parent folder {out.parent} ({e.strerror})") from None
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise OutputError(f"{output}: its folder {out.parent} is not writable")
    with _signals_raise():
        lock = _lock(out)
        try:
            lock.__enter__()
        except OSError as e:
            raise OutputError(f"{output}: cannot write beside it in {out.parent} ({e.strerror})") from None
        try:
            _sweep(out)
            yield
        finally:
            lock.__exit__(None, None, None)


@contextlib.contextmanager
def atomic_output(output: Path | str, inputs: Sequence[Path | str] = (), *, overwrite: bool = False,
                  tool: str = "dexskills") -> Iterator[Path]:
    """Yield the path to write the output at (not yet existing: create it, e.g. with
    `LeRobotDataset.create(root=...)`), inside a private staging folder; on success publish
    it at `output` (see module docstring).

    Everything is checked before the caller reads its inputs, so a bad output costs nothing.
    """
    out = check_output(Path(output), [Path(p) for p in inputs], overwrite=overwrite)
    with _writer(out, output):
        checked = _identity(out)
        stage = _new_dir(out, _TMP)
        root = stage / out.name
        try:
            yield root
            if not root.is_dir():
                raise RuntimeError(f"{output}: the command wrote nothing; no output was created")
            (root / MARKER).write_text(json.dumps({"tool": tool, "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}) + "\n")
            _publish(root, out, checked)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def output_files(output: Path | str, inputs: Sequence[Path | str] = ()) -> Iterator[Path]:
    """Yield a staging folder; on success move each file written there into the folder `output`
    (created if needed), replacing only files of the same name: commands whose outputs share
    a folder (`segment`, then `evaluate`) keep each other's files, and a failure leaves the
    folder as it was."""
    out = check_overlap(output, inputs)
    with _writer(out, output):
        stage = _new_dir(out, _TMP)
        try:
            yield stage
            out.mkdir(exist_ok=True)
            for f in sorted(stage.iterdir()):
                os.replace(f, out / f.name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


def _publish(stage: Path, out: Path, checked: tuple[int, int] | None) -> None:
    """Rename `stage` to `out`, replacing only the folder identified by `checked`."""
    if checked is None:
        _rename_noreplace(stage, out)
        return
    if _identity(out) != checked:
        raise FileExistsError(f"{out}: was replaced by something else while this command ran; nothing was replaced "
                              "(the new output was discarded)")
    old = out.parent / f".{out.name}.{_OLD}-{os.getpid()}-{secrets.token_hex(4)}"
    os.rename(out, old)
    try:
        _rename_noreplace(stage, out)
    except BaseException:
        os.rename(old, out)  # put the previous output back
        raise
    shutil.rmtree(old, ignore_errors=True)
