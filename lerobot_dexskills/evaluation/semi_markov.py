"""A duration-aware offline decoder: the most likely skill segmentation of a whole recording.

Frame-wise smoothing (the paper's 1.5 s look-ahead) decides every frame on its own, so one
recording-specific confusion flickers into short spurious segments. A hidden semi-Markov
model decodes the whole demonstration at once (it is offline: the one-shot setting gives the
segmenter the full recording). A segmentation is a sequence of (skill, duration) segments,
scored by

    sum over segments of   sum_frames log p(skill | frame) - prior_weight * log p(skill)
                         + duration_weight * log P(duration | skill)
                         + log P(skill | previous skill)

and maximised exactly by dynamic programming (`decode`). Its parts:

- frame scores: the segmenter's per-frame probabilities; dividing out the training class
  prior (`prior_weight` 1) turns posteriors into scaled likelihoods, as hybrid HMMs do;
- durations: a log-normal per skill, fitted to the lengths of that skill's primitive
  demonstrations (`DurationPrior.fit`), widened by `min_log_std` since operators in long
  demonstrations are not timed like the primitives;
- transitions: uniform over the other skills, with the Table I grammar's "pre -> skill"
  pairs (PreTouch -> Touch, PreGrasp -> Grasp, PreRotate -> Rotate) `pre_bonus` times more
  likely; a skill never follows itself (that would be one longer segment).

Nothing is fitted to a long-horizon recording: durations come from primitives, the grammar
from the paper's taxonomy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from lerobot_dexskills.skills import SKILLS


@dataclass(frozen=True)
class DurationPrior:
    """Log-normal segment durations per skill, in frames."""

    log_mean: np.ndarray  # [C] mean of log(duration in frames)
    log_std: np.ndarray  # [C]

    @staticmethod
    def fit(lengths: dict[int, list[int]], *, min_log_std: float = 0.5, num_skills: int = len(SKILLS)) -> DurationPrior:
        """Fit to demonstration lengths per skill index; a skill without demonstrations gets the
        median of the others with a wide spread."""
        mean, std = np.zeros(num_skills), np.zeros(num_skills)
        fitted = {c: np.log(np.asarray(v, dtype=np.float64)) for c, v in lengths.items() if len(v)}
        if not fitted:
            raise ValueError("no demonstration lengths to fit a duration prior to")
        fallback = float(np.median([x.mean() for x in fitted.values()]))
        for c in range(num_skills):
            x = fitted.get(c)
            mean[c] = x.mean() if x is not None else fallback
            std[c] = max(float(x.std()) if x is not None and len(x) > 1 else 1.0, min_log_std)
        return DurationPrior(mean, std)

    def log_pdf(self, max_duration: int) -> np.ndarray:
        """[C, max_duration + 1] log-probability of each duration 1..max_duration (index 0 unused),
        normalised over that range."""
        d = np.arange(1, max_duration + 1, dtype=np.float64)
        z = (np.log(d)[None] - self.log_mean[:, None]) / self.log_std[:, None]
        logp = -0.5 * z**2 - np.log(d)[None]
        logp -= np.logaddexp.reduce(logp, axis=1, keepdims=True)
        return np.concatenate([np.full((len(self.log_mean), 1), -np.inf), logp], axis=1)


def grammar_transitions(pre_bonus: float = 5.0, num_skills: int = len(SKILLS)) -> np.ndarray:
    """[C, C] log P(next | previous): uniform over other skills, "pre -> skill" favoured."""
    weights = np.ones((num_skills, num_skills))
    by_name = {s.name: s.index for s in SKILLS}
    for s in SKILLS:
        if s.pre is not None and s.pre in by_name:
            weights[by_name[s.pre], s.index] = pre_bonus
    np.fill_diagonal(weights, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(weights / weights.sum(axis=1, keepdims=True))


def decode(probs: ArrayLike, durations: DurationPrior, *, class_prior: ArrayLike | None = None, prior_weight: float = 1.0,
           duration_weight: float = 1.0, transitions: np.ndarray | None = None, max_duration: int | None = None) -> np.ndarray:
    """The highest-scoring segmentation of `probs` [T, C] (see module docstring): labels [T]."""
    p = np.asarray(probs, dtype=np.float64)
    if p.ndim != 2 or not len(p) or not np.isfinite(p).all():
        raise ValueError(f"probs must be a finite [T, C] array with T >= 1, got shape {p.shape}")
    t_len, n = p.shape
    frame = np.log(np.clip(p, 1e-12, None))
    if class_prior is not None and prior_weight:
        frame -= prior_weight * np.log(np.clip(np.asarray(class_prior, dtype=np.float64), 1e-12, None))[None]
    cum = np.vstack([np.zeros((1, n)), np.cumsum(frame, axis=0)])  # cum[t] = sum of frames < t
    dmax = min(t_len, max_duration or int(np.ceil(np.exp(durations.log_mean + 3 * durations.log_std).max())))
    dur = duration_weight * durations.log_pdf(dmax)  # [C, dmax + 1]
    trans = grammar_transitions(num_skills=n) if transitions is None else transitions

    value = np.full((t_len + 1, n), -np.inf)  # best score of frames < t with a segment of c ending at t
    entry = np.zeros((t_len + 1, n))  # best score to start a segment of c at t (t = 0: no predecessor)
    entry_from = np.full((t_len + 1, n), -1, dtype=np.int64)
    back_d = np.zeros((t_len + 1, n), dtype=np.int64)
    for t in range(1, t_len + 1):
        d = np.arange(1, min(dmax, t) + 1)
        start = t - d  # [D]
        scores = cum[t][None] - cum[start] + dur[:, d].T + entry[start]  # [D, C]
        best = scores.argmax(axis=0)
        value[t], back_d[t] = scores[best, np.arange(n)], d[best]
        if t < t_len:  # a segment starting at t follows the best other skill ending at t
            cand = value[t][:, None] + trans  # [prev, next]
            entry_from[t] = cand.argmax(axis=0)
            entry[t] = cand.max(axis=0)
    labels = np.empty(t_len, dtype=np.int64)
    t, c = t_len, int(value[t_len].argmax())
    while t > 0:
        d = int(back_d[t, c])
        labels[t - d : t] = c
        t, c = t - d, int(entry_from[t - d, c])
    return labels
