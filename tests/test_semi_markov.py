"""The duration-aware decoder on hand-made probabilities: exact optimum, flicker removed."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lerobot_dexskills.evaluation.semi_markov import DurationPrior, decode, grammar_transitions
from lerobot_dexskills.skills import skill


def _probs(labels: list[int], n: int = 4, p: float = 0.7) -> np.ndarray:
    out = np.full((len(labels), n), (1 - p) / (n - 1))
    out[np.arange(len(labels)), labels] = p
    return out


def test_flicker_inside_a_long_segment_is_removed():
    truth = [0] * 30 + [1] * 30
    noisy = list(truth)
    noisy[10:13] = [2, 2, 2]  # a 3-frame confusion, far shorter than any skill lasts
    prior = DurationPrior(np.log([30.0] * 4), np.full(4, 0.3))
    assert decode(_probs(noisy), prior, transitions=np.log(np.full((4, 4), 0.25))).tolist() == truth


def test_decode_is_the_exact_optimum_of_its_score():
    """Brute force over every segmentation of a short sequence gives the same labels."""
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.ones(3), size=7)
    prior = DurationPrior(np.log([2.0, 3.0, 1.5]), np.array([0.5, 0.7, 0.4]))
    trans = np.log(np.array([[1e-300, 0.7, 0.3], [0.5, 1e-300, 0.5], [0.2, 0.8, 1e-300]]))
    dur = prior.log_pdf(7)
    best, best_score = None, -np.inf
    for cuts in itertools.chain.from_iterable(itertools.combinations(range(1, 7), k) for k in range(7)):
        bounds = [0, *cuts, 7]
        for labels in itertools.product(range(3), repeat=len(bounds) - 1):
            if any(a == b for a, b in zip(labels, labels[1:])):
                continue
            score = sum(np.log(probs[s:e, c]).sum() + dur[c, e - s] for c, s, e in zip(labels, bounds, bounds[1:]))
            score += sum(trans[a, b] for a, b in zip(labels, labels[1:]))
            if score > best_score:
                best_score, best = score, np.repeat(labels, np.diff(bounds))
    assert decode(probs, prior, transitions=trans, max_duration=7).tolist() == best.tolist()


def test_grammar_favours_pre_then_skill_and_forbids_self_transitions():
    trans = grammar_transitions(pre_bonus=5.0)
    pre, grasp, reach = skill("pre_grasp").index, skill("grasp").index, skill("reach").index
    assert np.isneginf(np.diag(trans)).all()
    assert np.isclose(trans[pre, grasp] - trans[pre, reach], np.log(5.0))
    assert np.allclose(np.exp(trans).sum(axis=1), 1.0)


def test_duration_prior_fit_and_bad_input():
    prior = DurationPrior.fit({0: [20, 40], 1: [10]}, min_log_std=0.5, num_skills=3)
    assert np.isclose(prior.log_mean[0], np.log(np.sqrt(800)))
    assert prior.log_std[1] == 1.0 and prior.log_mean[2] == np.median([prior.log_mean[0], prior.log_mean[1]])
    assert np.allclose(np.exp(prior.log_pdf(100)[:, 1:]).sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="no demonstration lengths"):
        DurationPrior.fit({})
    with pytest.raises(ValueError, match="finite"):
        decode(np.full((3, 2), np.nan), prior)
