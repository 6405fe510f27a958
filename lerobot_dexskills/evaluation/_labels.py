"""Validation and run-length encoding of per-frame label sequences, shared by metrics and plots."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from lerobot_dexskills.skills import UNLABELLED


def as_labels(values: ArrayLike, name: str, allow_unlabelled: bool) -> np.ndarray:
    """`values` as a 1-D int64 array of class ids (>= 0, or UNLABELLED where allowed)."""
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D [T] class ids, got shape {arr.shape}")
    if arr.size == 0:
        return arr.astype(np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer class ids, got dtype {arr.dtype}")
    lowest = UNLABELLED if allow_unlabelled else 0
    if arr.min() < lowest:
        allowed = f"class ids >= 0 or {UNLABELLED} (unlabelled)" if allow_unlabelled else "class ids >= 0"
        raise ValueError(f"{name} must hold {allowed}, found {int(arr.min())}")
    return arr.astype(np.int64)


def as_label_pair(y_true: ArrayLike, y_pred: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (ground truth, prediction) pair: same length, y_true may be UNLABELLED."""
    true = as_labels(y_true, "y_true", allow_unlabelled=True)
    pred = as_labels(y_pred, "y_pred", allow_unlabelled=False)
    if true.shape != pred.shape:
        raise ValueError(f"y_true and y_pred must have the same length, got {len(true)} and {len(pred)}")
    return true, pred


def runs(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of equal labels: (values, starts, ends), ends exclusive."""
    if labels.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [labels.size]))
    return labels[starts], starts, ends
