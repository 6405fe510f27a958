"""Smoothing and segmentation metrics, checked against values worked out by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lerobot_dexskills.evaluation.metrics import METRIC_KEYS, labelled_frames, pooled_and_per_episode, segmentation_metrics
from lerobot_dexskills.evaluation.smoothing import CausalSmoother, smooth_causal, smooth_offline

approx = pytest.approx

# 5 samples, 2 classes, window 3 (rows sum to 1).
PROBS = np.array([[0.9, 0.1], [0.2, 0.8], [0.3, 0.7], [0.6, 0.4], [0.9, 0.1]])


# ---------------------------------------------------------------- smoothing


def test_offline_window_looks_ahead_and_is_truncated_at_the_end():
    labels, conf = smooth_offline(PROBS, window=3)
    # j=0: rows 0-2 -> [1.4, 1.6] -> 1, 1.6/3    j=1: rows 1-3 -> [1.1, 1.9] -> 1, 1.9/3
    # j=2: rows 2-4 -> [1.8, 1.2] -> 0, 1.8/3    j=3: rows 3-4 only -> [1.5, 0.5] -> 0, 1.5/2
    # j=4: row 4 only -> [0.9, 0.1] -> 0, 0.9/1
    assert labels.tolist() == [1, 1, 0, 0, 0]
    assert conf.tolist() == approx([1.6 / 3, 1.9 / 3, 1.8 / 3, 0.75, 0.9])


def test_causal_window_looks_back_and_is_truncated_at_the_start():
    labels, conf = smooth_causal(PROBS, window=3)
    # j=0: row 0 only -> [0.9, 0.1] -> 0, 0.9   j=1: rows 0-1 -> [1.1, 0.9] -> 0, 1.1/2
    # j=2: rows 0-2 -> [1.4, 1.6] -> 1, 1.6/3   j=3: rows 1-3 -> [1.1, 1.9] -> 1, 1.9/3
    # j=4: rows 2-4 -> [1.8, 1.2] -> 0, 1.8/3
    assert labels.tolist() == [0, 0, 1, 1, 0]
    assert conf.tolist() == approx([0.9, 0.55, 1.6 / 3, 1.9 / 3, 0.6])


def test_window_one_is_plain_argmax_and_a_long_window_sums_everything():
    for smooth in (smooth_offline, smooth_causal):
        labels, conf = smooth(PROBS, window=1)
        assert labels.tolist() == PROBS.argmax(axis=1).tolist()
        assert conf.tolist() == approx(PROBS.max(axis=1).tolist())
    # window >= T: offline j=0 and causal j=T-1 both sum all rows -> [2.9, 2.1] -> 0
    assert smooth_offline(PROBS, window=100)[0][0] == 0
    assert smooth_causal(PROBS, window=100)[0][-1] == 0
    assert smooth_offline(PROBS, window=100)[1][0] == approx(2.9 / 5)


def test_default_window_is_the_papers_30_samples():
    # class 1 wins one isolated sample; the 30-sample window votes it away
    probs = np.tile([0.7, 0.3], (60, 1))
    probs[10] = [0.0, 1.0]
    assert smooth_offline(probs)[0].tolist() == [0] * 60
    assert probs.argmax(axis=1)[10] == 1


def test_causal_smoother_equals_offline_causal_bitwise():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(3, 50, 6))
    probs = np.exp(logits) / np.exp(logits).sum(axis=-1, keepdims=True)
    smoother = CausalSmoother(window=7)
    online = [smoother.update(probs[:, t].astype(np.float32)) for t in range(50)]
    labels = np.stack([o[0] for o in online], axis=1)
    conf = np.stack([o[1] for o in online], axis=1)
    for b in range(3):
        ref_labels, ref_conf = smooth_causal(probs[b].astype(np.float32), window=7)
        np.testing.assert_array_equal(labels[b], ref_labels)
        np.testing.assert_array_equal(conf[b], ref_conf)


def test_causal_smoother_resets_rows_independently():
    rng = np.random.default_rng(1)
    probs = rng.dirichlet(np.ones(4), size=(2, 20))
    smoother = CausalSmoother(window=5)
    for t in range(8):
        smoother.update(probs[:, t])
    smoother.reset(rows=[1])
    out = [smoother.update(probs[:, t]) for t in range(8, 20)]
    np.testing.assert_array_equal([o[1][0] for o in out], smooth_causal(probs[0], 5)[1][8:])
    np.testing.assert_array_equal([o[1][1] for o in out], smooth_causal(probs[1, 8:], 5)[1])
    smoother.reset()
    assert smoother.update(probs[0, :3])[0].shape == (3,)  # a full reset allows a new batch size


def test_smoothing_rejects_bad_inputs():
    with pytest.raises(ValueError, match=r"probs must be \[T, C\]"):
        smooth_offline(np.ones(5))
    with pytest.raises(ValueError, match="window must be a positive int"):
        smooth_causal(PROBS, window=0)
    with pytest.raises(ValueError, match="window must be a positive int"):
        smooth_offline(PROBS, window=1.5)
    smoother = CausalSmoother(window=3)
    smoother.update(np.ones((2, 4)) / 4)
    with pytest.raises(ValueError, match=r"probs must keep shape \[B, C\] = \[2, 4\]"):
        smoother.update(np.ones((3, 4)) / 4)


# ---------------------------------------------------------------- metrics


def test_perfect_prediction_scores_one_everywhere():
    y = [0, 0, 0, 1, 1, 2, 2, 2]
    m = segmentation_metrics(y, y)
    assert set(m) == set(METRIC_KEYS)
    assert m == {k: (100.0 if k.startswith("edit") else 1.0) for k in METRIC_KEYS}


# GT: 10 x class 0, 10 x class 1. Prediction: one spurious class-1 frame at index 4.
OVERSEG_TRUE = [0] * 10 + [1] * 10
OVERSEG_PRED = [0] * 4 + [1] + [0] * 5 + [1] * 10


def test_over_segmentation_hurts_segment_metrics_not_accuracy():
    m = segmentation_metrics(OVERSEG_TRUE, OVERSEG_PRED)
    assert m["accuracy"] == approx(19 / 20)
    # class 0: tp 9, predicted 9, true 10 -> P 1, R 0.9, F 1.8/1.9 = 18/19
    # class 1: tp 10, predicted 11, true 10 -> P 10/11, R 1, F (20/11)/(21/11) = 20/21
    assert m["precision"] == approx((1 + 10 / 11) / 2)
    assert m["recall"] == approx((0.9 + 1) / 2)
    assert m["f1"] == approx((18 / 19 + 20 / 21) / 2)
    # IoU class 0: 9 / 10; class 1: 10 / 11
    assert m["mean_iou"] == approx((0.9 + 10 / 11) / 2)
    # segments pred [0, 1, 0, 1] vs true [0, 1]: Levenshtein 2, max length 4 -> (1 - 2/4) * 100
    assert m["edit"] == approx(50.0)
    # pred segments 0:[0,4) IoU 4/10 with GT 0:[0,10) -> tp at 0.10 and 0.25, fp at 0.50;
    # 1:[4,5) overlaps no class-1 GT -> fp; 0:[5,10) IoU 5/10: GT 0 taken at 0.10/0.25 -> fp,
    # free at 0.50 and 0.5 >= 0.5 -> tp; 1:[10,20) IoU 1 -> tp.  Every threshold: tp 2, fp 2,
    # fn 0 -> P 1/2, R 1, F1 = 2 * 0.5 / 1.5 = 2/3
    for k in ("f1@10", "f1@25", "f1@50"):
        assert m[k] == approx(2 / 3)


def test_boundary_shift_separates_the_overlap_thresholds():
    # GT 0:[0,10) 1:[10,20); prediction 0:[0,18) 1:[18,20)
    m = segmentation_metrics([0] * 10 + [1] * 10, [0] * 18 + [1] * 2)
    assert m["accuracy"] == approx(12 / 20)  # frames 10..17 wrong
    assert m["edit"] == approx(100.0)  # same segment order: edit ignores boundaries
    # IoU 0: 10/18 = 0.556, IoU 1: 2/10 = 0.2
    assert m["f1@10"] == approx(1.0)  # both tp
    assert m["f1@25"] == approx(0.5)  # tp 1, fp 1, fn 1 -> P = R = 1/2
    assert m["f1@50"] == approx(0.5)


def test_class_only_in_predictions_lowers_macro_precision_not_mean_iou():
    m = segmentation_metrics([0, 0, 0, 0, 1, 1, 1, 1], [0, 0, 0, 2, 1, 1, 1, 1])
    assert m["accuracy"] == approx(7 / 8)
    # classes {0, 1, 2}: class 0 P 3/3 R 3/4 F 6/7; class 1 P R F 1; class 2 (never true) P R F 0
    assert m["precision"] == approx((1 + 1 + 0) / 3)
    assert m["recall"] == approx((0.75 + 1 + 0) / 3)
    assert m["f1"] == approx((6 / 7 + 1 + 0) / 3)
    # mean IoU over GT classes {0, 1} only: (3/4 + 4/4) / 2; over the union {0, 1, 2}: class 2 IoU 0
    assert m["mean_iou"] == approx(0.875)
    assert m["mean_iou_union"] == approx((0.75 + 1 + 0) / 3)
    # segments pred [0, 2, 1] vs true [0, 1]: one insertion -> (1 - 1/3) * 100
    assert m["edit"] == approx(200 / 3)
    # 0:[0,3) IoU 3/4 tp; 2:[3,4) fp; 1:[4,8) IoU 1 tp -> P 2/3, R 1, F1 0.8
    for k in ("f1@10", "f1@25", "f1@50"):
        assert m[k] == approx(0.8)


def test_unlabelled_frames_are_excluded_and_split_segments():
    y_true = [-1, -1, 0, 0, 0, -1, 1, 1, -1]
    y_pred = [1, 1, 0, 0, 1, 1, 1, 1, 0]
    t, p = labelled_frames(y_true, y_pred)
    assert t.tolist() == [0, 0, 0, 1, 1] and p.tolist() == [0, 0, 1, 1, 1]
    m = segmentation_metrics(y_true, y_pred)
    assert m["accuracy"] == approx(4 / 5)
    # class 0: P 2/2 R 2/3 F 0.8; class 1: P 2/3 R 2/2 F 0.8
    assert m["precision"] == approx(5 / 6)
    assert m["recall"] == approx(5 / 6)
    assert m["f1"] == approx(0.8)
    # IoU class 0: 2 / 3; class 1: 2 / 3
    assert m["mean_iou"] == approx(2 / 3)
    # predicted 1 at frame 4 and at 6-7 is split by the unlabelled frame 5:
    # pred segments [0, 1, 1] vs true [0, 1] -> Levenshtein 1, max 3 -> 200/3 (100 without the split)
    assert m["edit"] == approx(200 / 3)
    # 0:[2,4) IoU 2/3 with GT 0:[2,5) tp; 1:[4,5) vs GT 1:[6,8) no overlap fp; 1:[6,8) IoU 1 tp
    # -> tp 2, fp 1, fn 0 -> F1 0.8
    for k in ("f1@10", "f1@25", "f1@50"):
        assert m[k] == approx(0.8)
    # all frames (MS-TCN): pred segments 1:[0,2) 0:[2,4) 1:[4,8) 0:[8,9) vs true 0:[2,5) 1:[6,8)
    # edit: [1, 0, 1, 0] vs [0, 1] -> Levenshtein 2, max 4 -> 50
    assert m["edit_all_frames"] == approx(50.0)
    # 1:[0,2) fp (no overlap); 0:[2,4) IoU 2/3 tp; 1:[4,8) IoU 2/4 with GT 1:[6,8): tp at 0.10,
    # 0.25 and 0.50; 0:[8,9) fp -> tp 2, fp 2, fn 0 -> P 1/2, R 1, F1 2/3
    for k in ("f1@10", "f1@25", "f1@50"):
        assert m[f"{k}_all_frames"] == approx(2 / 3)
    assert m["mean_iou_union"] == m["mean_iou"]  # no class only predicted on labelled frames


def test_pooled_concatenates_frames_averages_edit_and_sums_segment_counts():
    episodes = {"a": ([0, 0, 1, 1], [0, 0, 1, 1]), "b": (OVERSEG_TRUE, OVERSEG_PRED)}
    out = pooled_and_per_episode(episodes)
    assert out["per_episode"]["b"] == segmentation_metrics(OVERSEG_TRUE, OVERSEG_PRED)
    assert out["per_episode"]["a"]["edit"] == 100.0
    pooled = out["pooled"]
    # 24 frames, 1 wrong
    assert pooled["accuracy"] == approx(23 / 24)
    # class 0: true 12, predicted 11, tp 11 -> P 1, R 11/12, F 22/23
    # class 1: true 12, predicted 13, tp 12 -> P 12/13, R 1, F 24/25
    assert pooled["precision"] == approx((1 + 12 / 13) / 2)
    assert pooled["recall"] == approx((11 / 12 + 1) / 2)
    assert pooled["f1"] == approx((22 / 23 + 24 / 25) / 2)
    assert pooled["mean_iou"] == approx((11 / 12 + 12 / 13) / 2)
    assert pooled["edit"] == approx((100 + 50) / 2)
    # tp/fp/fn: a (2, 0, 0) + b (2, 2, 0) = (4, 2, 0) -> P 2/3, R 1 -> F1 0.8 (mean of F1s would be 0.833)
    for k in ("f1@10", "f1@25", "f1@50"):
        assert pooled[k] == approx(0.8)
        assert pooled[f"{k}_all_frames"] == approx(0.8)  # no gaps: both definitions agree
    assert pooled["edit_all_frames"] == pooled["edit"]
    json.dumps(out)
    assert all(type(v) is float for m in [pooled, *out["per_episode"].values()] for v in m.values())


def test_metrics_reject_bad_inputs():
    with pytest.raises(ValueError, match="same length"):
        segmentation_metrics([0, 1], [0])
    with pytest.raises(ValueError, match=r"y_true must be 1-D"):
        segmentation_metrics([[0, 1]], [[0, 1]])
    with pytest.raises(ValueError, match="integer class ids"):
        segmentation_metrics([0.0, 1.0], [0, 1])
    with pytest.raises(ValueError, match="y_pred must hold class ids >= 0"):
        segmentation_metrics([0, 1], [0, -1])
    with pytest.raises(ValueError, match="no labelled frame"):
        segmentation_metrics([-1, -1], [0, 1])
    with pytest.raises(ValueError, match="episode 'x': y_true has no labelled frame"):
        pooled_and_per_episode({"ok": ([0], [0]), "x": ([-1], [0])})
    with pytest.raises(ValueError, match="at least one episode"):
        pooled_and_per_episode({})
