"""Temporal smoothing of per-sample skill probabilities, as the paper's evaluation does it.

The paper labels sample j with the argmax of the softmax probabilities summed over the
window j ... j+W-1 (W = 30 samples = 1.5 s at 20 fps). That window looks ahead, so it is
only usable offline; the causal variant sums over j-W+1 ... j instead, for online use.

Window edges: windows are truncated, never padded. Offline, the last W-1 samples sum over
j ... T-1; causally, the first W-1 samples sum over 0 ... j. The confidence is the mean
probability of the chosen class over the samples actually in the window, so it stays in
[0, 1] at the edges too. Ties go to the lowest class id (numpy's argmax).

Both versions use one float64 cumulative sum, and `CausalSmoother` keeps the same running
sum per batch row, so offline-causal and online results are bitwise identical.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

DEFAULT_WINDOW = 30  # samples: the paper's 1.5 s at the release's 20 fps


def _check_window(window: int) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be a positive int number of samples (seconds x fps), got {window!r}")
    return int(window)


def _as_probs(probs: ArrayLike, name: str, ndim_desc: str) -> np.ndarray:
    if hasattr(probs, "detach"):  # a torch tensor, possibly on an accelerator
        probs = probs.detach().cpu().numpy()
    arr = np.asarray(probs, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] == 0:
        raise ValueError(f"{name} must be {ndim_desc} with at least one class, got shape {arr.shape}")
    return arr


def _decide(sums: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Argmax of windowed sums [N, C] and the chosen class's mean probability in the window."""
    labels = sums.argmax(axis=1)
    confidence = sums[np.arange(len(sums)), labels] / counts
    return labels.astype(np.int64), confidence


def smooth_offline(probs: ArrayLike, window: int = DEFAULT_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """The paper's look-ahead smoothing of `probs [T, C]`: (labels [T], confidence [T])."""
    p = _as_probs(probs, "probs", "[T, C]")
    w = _check_window(window)
    t = len(p)
    prefix = np.concatenate((np.zeros((1, p.shape[1])), np.cumsum(p, axis=0)))  # prefix[k] = sum p[:k]
    end = np.minimum(np.arange(t) + w, t)
    return _decide(prefix[end] - prefix[:t], (end - np.arange(t)).astype(np.float64))


def smooth_causal(probs: ArrayLike, window: int = DEFAULT_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Causal smoothing of `probs [T, C]` over j-W+1 ... j: (labels [T], confidence [T])."""
    p = _as_probs(probs, "probs", "[T, C]")
    w = _check_window(window)
    cum = np.cumsum(p, axis=0)  # cum[j] = sum p[:j+1]
    sums = cum.copy()
    sums[w:] -= cum[:-w]
    counts = np.minimum(np.arange(len(p)) + 1, w).astype(np.float64)
    return _decide(sums, counts)


class CausalSmoother:
    """Online causal smoothing, one history per batch row (e.g. per parallel environment).

    Keeps each row's running cumulative sum and the last W of them, so a step costs
    O(B x C) and equals `smooth_causal` on the row's whole sequence since its last reset.
    """

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        self.window = _check_window(window)
        self._cum: np.ndarray | None = None  # [B, C] sum of every sample since reset
        self._ring: np.ndarray | None = None  # [W, B, C] past values of _cum, by step % W
        self._steps: np.ndarray | None = None  # [B] samples seen since reset

    def reset(self, rows: ArrayLike | None = None) -> None:
        """Forget every row (the batch size may then change), or only `rows` (indices or bool mask)."""
        if rows is None:
            self._cum = self._ring = self._steps = None
        elif self._cum is not None:
            idx = np.asarray(rows)
            self._cum[idx] = 0.0
            self._ring[:, idx] = 0.0
            self._steps[idx] = 0

    def update(self, probs: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Add one sample per row, `probs [B, C]`: (labels [B], confidence [B])."""
        p = _as_probs(probs, "probs", "[B, C]")
        if self._cum is None:
            b, c = p.shape
            self._cum = np.zeros((b, c))
            self._ring = np.zeros((self.window, b, c))
            self._steps = np.zeros(b, dtype=np.int64)
        elif p.shape != self._cum.shape:
            raise ValueError(
                f"probs must keep shape [B, C] = {list(self._cum.shape)} between resets, got {list(p.shape)}"
            )
        rows = np.arange(len(p))
        slot = self._steps % self.window
        self._cum += p
        sums = self._cum - self._ring[slot, rows]  # the ring starts at 0: x - 0.0 == x, bit for bit
        self._ring[slot, rows] = self._cum
        self._steps += 1
        return _decide(sums, np.minimum(self._steps, self.window).astype(np.float64))
