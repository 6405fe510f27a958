"""Read and validate the authors' released DexSkills files.

A release folder holds `dataset/data_*.pt` (shuffled primitive windows),
`LH_dataset/data_K.pt` (long-horizon recordings in time order) and
`json_file/LH_final.json` (ground-truth intervals). Every problem is raised as a
`ReleaseError` naming the file, the field and what was expected, before anything
is written.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lerobot_dexskills.layout import FEATURE_DIM, FPS, STATE_DIM, WINDOW_FRAMES
from lerobot_dexskills.skills import Skill, from_release_name

PRIMITIVES_DIR = "dataset"
LONG_HORIZON_DIR = "LH_dataset"
GROUND_TRUTH_FILE = "json_file/LH_final.json"
_FILE_RE = re.compile(r"^data_(\d+)\.pt$")

# field -> width of one row (the first dimension is the number of samples)
_WIDTHS = {
    "state_input": WINDOW_FRAMES * STATE_DIM,
    "state_output": WINDOW_FRAMES * STATE_DIM,
    "feature_input": WINDOW_FRAMES * FEATURE_DIM,
    "feature_output": WINDOW_FRAMES * FEATURE_DIM,
    "action": 9,
}


def default_release_dir() -> Path:
    """Where the release is looked for: `$DEXSKILLS_DATA`, else `../shared/dexskills` (from the working directory)."""
    return Path(os.environ.get("DEXSKILLS_DATA", "../shared/dexskills"))


class ReleaseError(ValueError):
    """A release file is missing, unreadable or not in the expected layout."""

    def __init__(self, path: Path | str, field: str | None, message: str):
        where = f"{path}" + (f" [{field}]" if field else "")
        super().__init__(f"{where}: {message}")
        self.path, self.field = Path(path), field


@dataclass
class Samples:
    """The contents of one or more release `.pt` files, rows in file order."""

    state_input: np.ndarray  # [N, 81] float64: frames [t, t-2, t-4], newest first
    state_output: np.ndarray  # [N, 81]: the window 0.1 s later
    feature_input: np.ndarray  # [N, 249]
    feature_output: np.ndarray  # [N, 249]
    action: np.ndarray  # [N, 9]
    labels: list[str]  # release label names (placeholders in long-horizon files)
    source: list[tuple[str, int]]  # (file name, row) of each sample

    def __len__(self) -> int:
        return len(self.labels)

    @staticmethod
    def concat(parts: list[Samples]) -> Samples:
        return Samples(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in _WIDTHS),
            labels=[lab for p in parts for lab in p.labels],
            source=[s for p in parts for s in p.source],
        )


@dataclass(frozen=True)
class Interval:
    """One ground-truth segment, converted to frames as the authors do: [int(start*fps), int(end*fps))."""

    skill: Skill
    start_frame: int
    end_frame: int
    start_time: float
    end_time: float


def numbered_files(folder: Path) -> dict[int, Path]:
    """`data_K.pt` files of a folder keyed by K (never by listing order: numbers have gaps)."""
    if not folder.is_dir():
        raise ReleaseError(folder, None, "missing folder; expected a release folder with dataset/, LH_dataset/, json_file/")
    by_number: dict[int, list[Path]] = {}
    for p in sorted(folder.iterdir(), key=lambda p: (len(p.name), p.name)):
        if m := _FILE_RE.match(p.name):
            by_number.setdefault(int(m.group(1)), []).append(p)
    for number, paths in by_number.items():
        if len(paths) > 1:
            raise ReleaseError(paths[0], None, f"file number {number} also given by {', '.join(p.name for p in paths[1:])}; "
                               f"expected one data_{number}.pt")
        if paths[0].name != f"data_{number}.pt":
            raise ReleaseError(paths[0], None, f"leading zero in the file number; expected data_{number}.pt")
    files = {number: paths[0] for number, paths in by_number.items()}
    if not files:
        raise ReleaseError(folder, None, "no data_K.pt files found")
    return dict(sorted(files.items()))


def load_samples(path: Path, *, check_labels: bool = True) -> Samples:
    """Load one release `.pt` file with `weights_only=True` and validate every field."""
    try:
        raw = torch.load(path, weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as exc:
        reason = "refused: the pickle asks to run code or load non-tensor objects" if "Weights only" in str(exc) else f"not a valid torch file ({exc})"
        raise ReleaseError(path, None, f"{reason}; expected a dict of tensors saved with torch.save") from None
    except (EOFError, RuntimeError, zipfile.BadZipFile, OSError) as exc:
        raise ReleaseError(path, None, f"unreadable or truncated torch file ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # the weights-only unpickler fails in many ways on non-torch bytes
        raise ReleaseError(path, None, f"not a valid torch file ({type(exc).__name__}); expected a dict of tensors saved with torch.save") from None
    if not isinstance(raw, dict):
        raise ReleaseError(path, None, f"expected a dict with keys {[*_WIDTHS, 'label']}, got {type(raw).__name__}")
    missing = [k for k in (*_WIDTHS, "label") if k not in raw]
    if missing:
        raise ReleaseError(path, missing[0], f"missing key(s) {missing}; present: {sorted(raw)}")
    labels = raw["label"]
    if not isinstance(labels, (list, tuple)) or not all(isinstance(x, str) for x in labels):
        raise ReleaseError(path, "label", "expected a list of skill-name strings")
    n = len(labels)
    if n == 0:
        raise ReleaseError(path, "label", "0 samples; expected at least one")
    arrays = {}
    for field, width in _WIDTHS.items():
        value = raw[field]
        if not isinstance(value, torch.Tensor):
            raise ReleaseError(path, field, f"expected a tensor, got {type(value).__name__}")
        if value.ndim == 2 and value.shape[1] == width and value.shape[0] != n:
            raise ReleaseError(path, "label", f"{n} labels for {value.shape[0]} samples in {field}; expected one label per sample")
        if tuple(value.shape) != (n, width):
            raise ReleaseError(path, field, f"expected shape [{n}, {width}] (N = len(label)), got {list(value.shape)}")
        array = value.numpy().astype(np.float64, copy=False)
        bad = ~np.isfinite(array)
        if bad.any():
            row, col = map(int, np.argwhere(bad)[0])
            raise ReleaseError(path, field, f"{int(bad.sum())} NaN/Inf value(s), first at row {row}, column {col}; expected finite numbers")
        arrays[field] = array
    if check_labels:
        for row, name in enumerate(labels):
            try:
                from_release_name(name)
            except KeyError as exc:
                raise ReleaseError(path, "label", f"row {row}: {exc.args[0]}") from None
    return Samples(**arrays, labels=list(labels), source=[(path.name, i) for i in range(n)])


def load_primitive_samples(raw_dir: Path) -> Samples:
    """All primitive windows of a release, concatenated in file-number order."""
    files = numbered_files(raw_dir / PRIMITIVES_DIR)
    return Samples.concat([load_samples(p) for p in files.values()])


def load_ground_truth(raw_dir: Path) -> dict[str, list[Interval]]:
    """Ground-truth intervals per recording key (`LH_K`), validated and in time order."""
    path = raw_dir / GROUND_TRUTH_FILE
    if not path.is_file():
        raise ReleaseError(path, None, "missing ground-truth file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=_unique_keys(path))
    except UnicodeDecodeError as exc:
        raise ReleaseError(path, None, f"not UTF-8 text ({exc.reason} at byte {exc.start}); expected a UTF-8 JSON file") from None
    except json.JSONDecodeError as exc:
        raise ReleaseError(path, None, f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ReleaseError(path, None, "expected an object {LH_K: [{start_time, end_time, label}, ...]}")
    out: dict[str, list[Interval]] = {}
    for key, entries in data.items():
        if not re.fullmatch(r"LH_[1-9]\d*", key) or not isinstance(entries, list):
            raise ReleaseError(path, key, "expected a key LH_K (K a number without leading zeros, as in data_K.pt) "
                               "with a list of intervals")
        intervals = []
        for i, e in enumerate(entries):
            field = f"{key}[{i}]"
            if not isinstance(e, dict) or not {"start_time", "end_time", "label"} <= set(e):
                raise ReleaseError(path, field, "expected {start_time, end_time, label}")
            start, end = e["start_time"], e["end_time"]
            if (not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (start, end))
                    or not 0 <= start < end):
                raise ReleaseError(path, field, f"expected finite times 0 <= start_time < end_time, got {start!r}, {end!r}")
            try:
                skill = from_release_name(e["label"])
            except KeyError as exc:
                raise ReleaseError(path, f"{field}.label", exc.args[0]) from None
            intervals.append(Interval(skill, int(start * FPS), int(end * FPS), float(start), float(end)))
        intervals.sort(key=lambda iv: iv.start_frame)
        for a, b in zip(intervals, intervals[1:]):
            if b.start_frame < a.end_frame:
                raise ReleaseError(
                    path, key, f"intervals overlap: {a.skill.release_name} [{a.start_time}, {a.end_time}) and "
                    f"{b.skill.release_name} [{b.start_time}, {b.end_time}); expected disjoint intervals"
                )
        out[key] = intervals
    return out


def _unique_keys(path: Path):
    """A JSON `object_pairs_hook` refusing a key given twice (json keeps the last one silently)."""
    def hook(pairs: list[tuple[str, object]]) -> dict:
        seen: dict[str, object] = {}
        for key, value in pairs:
            if key in seen:
                raise ReleaseError(path, key, "key given twice; expected each key once")
            seen[key] = value
        return seen
    return hook


def frame_labels(intervals: list[Interval], num_frames: int, *, path: Path, key: str) -> np.ndarray:
    """Per-frame 0-based skill index (-1 outside every interval) for a recording of `num_frames`."""
    labels = np.full(num_frames, -1, dtype=np.int64)
    for iv in intervals:
        if iv.end_frame > num_frames:
            raise ReleaseError(
                path, key, f"interval {iv.skill.release_name} [{iv.start_time}, {iv.end_time}) s ends at frame "
                f"{iv.end_frame}, past the recording's {num_frames} frames"
            )
        labels[iv.start_frame : iv.end_frame] = iv.skill.index
    return labels
