"""Skill-segmentation metrics: the paper's frame metrics plus the field's segment metrics.

Frame metrics (the paper's, scored only on labelled frames, y_true == UNLABELLED excluded):
  accuracy; macro precision / recall / F1 over the classes in ground truth and predictions
  (scikit-learn's `precision_recall_fscore_support(average="macro", zero_division=0)`, so
  macro F1 is the mean of per-class F1s and a class only predicted scores 0 precision);
  mean_iou, the frame-level IoU |pred==c & true==c| / |pred==c | true==c| averaged over
  the classes present in the ground truth.

Segment metrics (MS-TCN's eval.py): edit, the segmental edit score in 0-100; f1@k in 0-1,
the segmental F1 at IoU threshold k/100. As there, each predicted segment in temporal order
takes the same-class ground-truth segment of highest IoU; it is a true positive if that IoU
is >= k/100 and that segment is not yet matched, else a false positive; unmatched
ground-truth segments are false negatives.

Unlabelled gaps: UNLABELLED plays MS-TCN's background class. Segments are computed on the
labelled frames only and never cross a gap: ground-truth segments are the runs of equal
labels between gaps, predicted segments the runs of equal predictions on labelled frames,
broken wherever an unlabelled frame intervenes (so one prediction spanning a gap counts as
two segments). Edit compares the segment label sequences of the whole recording.

Strict variants, reported beside (keys named for what they are), because the two choices
above are more lenient than the definitions they cite: `mean_iou_union` averages the IoU over
every class in the ground truth OR the predictions of the labelled frames (a class only
predicted costs an IoU of 0); `edit_all_frames` and `f1@k_all_frames` take the predicted
segments over ALL frames, as MS-TCN does with its background class: a prediction over an
unlabelled gap is a segment (a false positive) and one prediction spanning a gap is one segment.

Pooling over episodes: frame metrics concatenate every episode's labelled frames (as the
authors pool); edit is the mean of the episodes' edit scores and f1@k is computed from the
true/false positive and false negative counts summed over episodes, as MS-TCN does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike
from sklearn.metrics import precision_recall_fscore_support

from lerobot_dexskills.evaluation._labels import as_label_pair, runs
from lerobot_dexskills.skills import UNLABELLED, edit_distance

OVERLAPS = (10, 25, 50)  # f1@k thresholds, percent IoU
FRAME_KEYS = ("accuracy", "precision", "recall", "f1", "mean_iou")
PAPER_KEYS = (*FRAME_KEYS, "edit", *(f"f1@{k}" for k in OVERLAPS))
STRICT_KEYS = ("mean_iou_union", "edit_all_frames", *(f"f1@{k}_all_frames" for k in OVERLAPS))
METRIC_KEYS = (*PAPER_KEYS, *STRICT_KEYS)

Segments = tuple[np.ndarray, np.ndarray, np.ndarray]  # labels, starts, ends (exclusive)
Counts = tuple[int, int, int]  # true positives, false positives, false negatives


def labelled_frames(y_true: ArrayLike, y_pred: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate the pair and keep only frames inside labelled intervals (y_true != UNLABELLED)."""
    true, pred = as_label_pair(y_true, y_pred)
    keep = true != UNLABELLED
    return true[keep], pred[keep]


def _frame_metrics(true: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    precision, recall, f1, _ = precision_recall_fscore_support(true, pred, average="macro", zero_division=0)
    iou = {c: np.sum((pred == c) & (true == c)) / np.sum((pred == c) | (true == c)) for c in np.union1d(true, pred)}
    return {
        "accuracy": float(np.mean(true == pred)),
        "precision": float(precision),
        "recall": float(recall),
        "f1": float(f1),
        "mean_iou": float(np.mean([iou[c] for c in np.unique(true)])),
        "mean_iou_union": float(np.mean(list(iou.values()))),
    }


def _segments(labels: np.ndarray) -> Segments:
    """Runs of `labels` other than UNLABELLED."""
    values, starts, ends = runs(labels)
    keep = values != UNLABELLED
    return values[keep], starts[keep], ends[keep]


def _f1_counts(true_segs: Segments, pred_segs: Segments, overlap: float) -> Counts:
    true_labels, true_starts, true_ends = true_segs
    hits = np.zeros(len(true_labels), dtype=bool)
    tp = fp = 0
    for label, start, end in zip(*pred_segs):
        inter = np.minimum(end, true_ends) - np.maximum(start, true_starts)
        union = np.maximum(end, true_ends) - np.minimum(start, true_starts)
        iou = np.where(true_labels == label, inter / union, 0.0)
        best = int(iou.argmax())
        if iou[best] >= overlap and not hits[best]:
            tp += 1
            hits[best] = True
        else:
            fp += 1
    return tp, fp, int(len(true_labels) - hits.sum())


def _f1_from_counts(counts: Counts) -> float:
    tp, fp, fn = counts
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


def _segment_stats(true: np.ndarray, pred: np.ndarray, *, all_frames: bool = False) -> tuple[float, dict[int, Counts]]:
    """Edit score and f1 counts per threshold of one recording (y_true may hold gaps); the
    predicted segments are cut at the gaps, or taken over all frames with `all_frames`."""
    true_segs = _segments(true)
    pred_segs = _segments(pred if all_frames else np.where(true == UNLABELLED, UNLABELLED, pred))
    t_names, p_names = [str(v) for v in true_segs[0]], [str(v) for v in pred_segs[0]]
    edit = (1.0 - edit_distance(p_names, t_names) / max(len(p_names), len(t_names))) * 100.0
    return edit, {k: _f1_counts(true_segs, pred_segs, k / 100) for k in OVERLAPS}


def _checked_pair(y_true: ArrayLike, y_pred: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    true, pred = as_label_pair(y_true, y_pred)
    if not np.any(true != UNLABELLED):
        raise ValueError(f"y_true has no labelled frame (all {UNLABELLED}); nothing to score")
    return true, pred


def _score(true: np.ndarray, pred: np.ndarray) -> tuple[dict[str, float], dict[str, Counts]]:
    """Every metric of one checked recording, plus its f1 counts (keyed by metric) for pooling."""
    metrics = _frame_metrics(*labelled_frames(true, pred))
    counts: dict[str, Counts] = {}
    for suffix, all_frames in (("", False), ("_all_frames", True)):
        edit, per_k = _segment_stats(true, pred, all_frames=all_frames)
        metrics["edit" + suffix] = edit
        counts.update({f"f1@{k}{suffix}": c for k, c in per_k.items()})
    metrics.update({key: _f1_from_counts(c) for key, c in counts.items()})
    return {k: metrics[k] for k in METRIC_KEYS}, counts


def segmentation_metrics(y_true: ArrayLike, y_pred: ArrayLike) -> dict[str, float]:
    """Every metric of METRIC_KEYS for one recording, `y_true [T]` (UNLABELLED allowed), `y_pred [T]`."""
    return _score(*_checked_pair(y_true, y_pred))[0]


def pooled_and_per_episode(
    episodes: Mapping[str, tuple[ArrayLike, ArrayLike]],
) -> dict[str, dict]:
    """Metrics per episode and pooled over them: {"pooled": {...}, "per_episode": {key: {...}}}."""
    if not episodes:
        raise ValueError("episodes must map at least one episode key to (y_true, y_pred)")
    per_episode: dict[str, dict[str, float]] = {}
    trues, preds = [], []
    totals: dict[str, np.ndarray] = {}
    for key, (y_true, y_pred) in episodes.items():
        try:
            true, pred = _checked_pair(y_true, y_pred)
        except ValueError as err:
            raise ValueError(f"episode {key!r}: {err}") from None
        per_episode[key], counts = _score(true, pred)
        for k, c in counts.items():
            totals[k] = totals.get(k, np.zeros(3, dtype=np.int64)) + c
        t, p = labelled_frames(true, pred)
        trues.append(t)
        preds.append(p)
    pooled = _frame_metrics(np.concatenate(trues), np.concatenate(preds))
    for key in ("edit", "edit_all_frames"):
        pooled[key] = float(np.mean([m[key] for m in per_episode.values()]))
    pooled.update({key: _f1_from_counts(tuple(int(v) for v in c)) for key, c in totals.items()})
    return {"pooled": {k: pooled[k] for k in METRIC_KEYS}, "per_episode": per_episode}
