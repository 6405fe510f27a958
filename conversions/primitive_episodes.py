"""Rebuild the primitive demonstrations from the release's shuffled 3-frame windows.

How windows chain (see the release's LAYOUT.md): a window's frames are raw samples
[t, t-2, t-4] and its `state_output` is the window at t+2, so linking window w to
w' when `state_input[w'] == state_output[w]` (exact bytes) gives chains of every
other sample. Each demonstration is two interleaved chains (even and odd samples),
paired here by how well one chain's frames sit half-way between the other's.

Rules, applied in this order and reported with counts:
1. **Duplicates by state.** Windows are keyed by their `state_input` bytes and one
   copy per key is kept: keying by state leaves no window with two successors, so
   chains are unambiguous. Copies equal in every field count as exact duplicates,
   the rest as state duplicates (same state, other features). The kept copy is the
   first in file-number/row order at a chain's start, and after that the copy whose
   features continue the previous window's (so one demonstration's features are
   never spliced into another's); without such a copy, the first in file order.
2. **Chains** start at windows without a predecessor; a window with neither
   predecessor nor successor is an *isolated window*: reported, never made an episode.
3. **Pairing** (per skill): greedy by lowest `pair_cost`, accepted below
   `MAX_PAIR_COST` (true pairs cost <= ~1 in the release, wrong ones >= 2.5). The
   two orders of a pair (which chain holds the earlier sample) are both tried and
   the cheaper kept; either order reproduces every released window exactly.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from conversions.release import Samples
from lerobot_dexskills.layout import FEATURE_DIM, STATE_DIM, STATE_EE_POS, STATE_HAND_JOINTS
from lerobot_dexskills.skills import Skill, from_release_name

MAX_PAIR_COST = 1.75
_PAIR_DIMS = np.r_[STATE_HAND_JOINTS, STATE_EE_POS]  # continuous state dims; tactile/contact are near-binary


@dataclass
class PrimitiveEpisode:
    """One rebuilt demonstration: every raw sample in time order."""

    skill: Skill
    state: np.ndarray  # [T, 27]
    features: np.ndarray  # [T, 83]
    action: np.ndarray  # [T, 9]; the 4 leading and 2 trailing frames repeat the nearest released action
    sample_index: np.ndarray  # [T] int64: the released sample whose newest frame this is, -1 for edge frames
    pair_cost: float

    def __len__(self) -> int:
        return len(self.state)


@dataclass
class RebuildReport:
    windows: int = 0
    exact_duplicates: int = 0
    state_duplicates: int = 0
    chains: int = 0
    isolated_windows: Counter = field(default_factory=Counter)  # skill name -> count
    unpaired_chains: Counter = field(default_factory=Counter)  # chains left without a partner
    demonstrations: Counter = field(default_factory=Counter)
    max_pair_cost: float = 0.0
    feature_breaks: int = 0  # chained windows whose features do not continue their predecessor's

    def to_dict(self) -> dict:
        """JSON-ready counts (counters as plain dicts)."""
        return {k: dict(v) if isinstance(v, Counter) else v for k, v in vars(self).items()}


def _deduplicate(samples: Samples, report: RebuildReport) -> dict[bytes, list[int]]:
    """Copies of every state key, in file order; counts exact and same-state duplicates."""
    copies: dict[bytes, list[int]] = {}
    seen_full: set[bytes] = set()
    fields = ("state_input", "state_output", "feature_input", "feature_output", "action")
    for i, row in enumerate(samples.state_input):
        full = b"".join(getattr(samples, f)[i].tobytes() for f in fields) + samples.labels[i].encode()
        group = copies.setdefault(row.tobytes(), [])
        if group:
            if full in seen_full:
                report.exact_duplicates += 1
            else:
                report.state_duplicates += 1
        group.append(i)
        seen_full.add(full)
    return copies


def _chains(samples: Samples, copies: dict[bytes, list[int]], report: RebuildReport) -> list[list[int]]:
    """Chains of state keys, then one copy per key such that each window's features continue
    its predecessor's (same-state copies can carry another demonstration's features): every
    copy of the first key is tried as the start, the one with fewest breaks (then file order) wins."""
    successor = {}
    has_predecessor = set()
    for key, group in copies.items():
        nxt = samples.state_output[group[0]].tobytes()
        if nxt in copies:
            successor[key] = nxt
            has_predecessor.add(nxt)

    def follow(start: int, keys: list[bytes]) -> tuple[list[int], int]:
        chain, breaks = [start], 0
        for key in keys:
            expected = samples.feature_output[chain[-1]]
            match = next((c for c in copies[key] if np.allclose(samples.feature_input[c], expected, rtol=0, atol=1e-9)), None)
            breaks += match is None
            chain.append(copies[key][0] if match is None else match)
        return chain, breaks

    chains = []
    for key, group in copies.items():
        if key in has_predecessor:
            continue
        keys, last = [], key
        while last in successor:
            last = successor[last]
            keys.append(last)
        chain, breaks = min((follow(start, keys) for start in group), key=lambda cb: cb[1])
        report.feature_breaks += breaks
        chains.append(chain)
    return chains


def _chain_frames(samples: Samples, chain: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A chain's raw frames (every other sample): 2 history frames, one per window, 1 future frame."""
    s, f = STATE_DIM, FEATURE_DIM
    first, last = chain[0], chain[-1]
    state = np.concatenate([
        samples.state_input[first, None, 2 * s : 3 * s], samples.state_input[first, None, s : 2 * s],
        samples.state_input[chain, :s], samples.state_output[last, None, :s],
    ])
    feats = np.concatenate([
        samples.feature_input[first, None, 2 * f : 3 * f], samples.feature_input[first, None, f : 2 * f],
        samples.feature_input[chain, :f], samples.feature_output[last, None, :f],
    ])
    window = np.concatenate([[-1, -1], chain, [-1]]).astype(np.int64)
    return state, feats, window


def pair_cost(early: np.ndarray, late: np.ndarray) -> float:
    """How far `late`'s frames sit from the midpoints of `early`'s neighbouring frames,
    in units of `early`'s mean step per dim (inf when lengths cannot interleave)."""
    if len(early) - len(late) not in (0, 1):
        return float("inf")
    n = min(len(late), len(early) - 1)
    e, o = early[:, _PAIR_DIMS], late[:n, _PAIR_DIMS]
    mid = (e[:n] + e[1 : n + 1]) / 2
    step = np.abs(np.diff(e, axis=0)).mean(axis=0) + 1e-6
    return float(np.mean(np.abs(o - mid) / step))


def _interleave(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty((len(a) + len(b), *a.shape[1:]), dtype=a.dtype)
    out[0::2], out[1::2] = a, b
    return out


def _hold_edges(action: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Actions per frame: the released one where the frame is a window's newest frame; the
    4 leading / 2 trailing edge frames (history and future only) repeat the nearest one."""
    valid = np.flatnonzero(window >= 0)  # contiguous: edge frames exist only at both ends
    return action[window[np.clip(np.arange(len(window)), valid[0], valid[-1])]]


def rebuild_episodes(samples: Samples) -> tuple[list[PrimitiveEpisode], RebuildReport]:
    """Rebuild every demonstration; episodes ordered by skill index, then first released sample."""
    report = RebuildReport(windows=len(samples))
    chains = _chains(samples, _deduplicate(samples, report), report)
    report.chains = len(chains)
    frames = [_chain_frames(samples, c) for c in chains]

    by_skill: dict[str, list[int]] = defaultdict(list)
    for ci, chain in enumerate(chains):
        if len(chain) == 1:  # chains to nothing: no predecessor, no successor
            report.isolated_windows[from_release_name(samples.labels[chain[0]]).name] += 1
        else:
            by_skill[samples.labels[chain[0]]].append(ci)
    if any(len({samples.labels[w] for w in c}) > 1 for c in chains):
        raise ValueError("a chain of windows mixes skill labels; the release's windows are inconsistent")

    episodes = []
    for label, members in by_skill.items():
        candidates = sorted(
            (pair_cost(frames[i][0], frames[j][0]), i, j) for i in members for j in members if i != j
        )
        used: set[int] = set()
        for cost, i, j in candidates:
            if cost > MAX_PAIR_COST:
                break
            if i in used or j in used:
                continue
            used |= {i, j}
            (s_a, f_a, w_a), (s_b, f_b, w_b) = frames[i], frames[j]
            window = _interleave(w_a, w_b)
            episodes.append(PrimitiveEpisode(
                skill=from_release_name(label),
                state=_interleave(s_a, s_b),
                features=_interleave(f_a, f_b),
                action=_hold_edges(samples.action, window),
                sample_index=window,
                pair_cost=cost,
            ))
            report.max_pair_cost = max(report.max_pair_cost, cost)
        if left := len(set(members) - used):
            report.unpaired_chains[from_release_name(label).name] = left
    episodes.sort(key=lambda e: (e.skill.index, int(e.sample_index[e.sample_index >= 0].min())))
    report.demonstrations = Counter(e.skill.name for e in episodes)
    return episodes, report
