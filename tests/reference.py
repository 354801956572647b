"""Helpers shared by the priority-structure tests (test_sumtree.py, test_ranked.py)."""

import numpy as np
from scipy import stats


def item(value):
    """A single priority from indexing with an int (a 0-d array, a scalar or a 1-element array)."""
    return np.asarray(value).item()


def last_write_wins(indices, priorities):
    """Collapse duplicate indices, keeping the last priority given for each.

    (Plain numpy fancy assignment does not guarantee which duplicate wins.)"""
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    pri = np.asarray(priorities, dtype=np.float64).reshape(-1)
    unique, first_in_reversed = np.unique(idx[::-1], return_index=True)
    return unique, pri[::-1][first_in_reversed]


def slice_probabilities(weights, batch_size):
    """P[j, i]: probability that stratified draw j picks item i (overlap of i's interval with slice j)."""
    edges = np.concatenate([[0.0], np.cumsum(np.asarray(weights, dtype=np.float64))])
    edges /= edges[-1]
    cuts = np.arange(batch_size + 1)[:, None] / batch_size
    lo = np.maximum(edges[None, :-1], cuts[:-1])
    hi = np.minimum(edges[None, 1:], cuts[1:])
    return np.clip(hi - lo, 0.0, None) * batch_size


def assert_frequencies(counts, probabilities, threshold=1e-3):
    """Chi-square goodness of fit; items of probability 0 must never be drawn."""
    probabilities = np.where(probabilities > 1e-12, probabilities, 0.0)
    probabilities = probabilities / probabilities.sum()
    support = probabilities > 0
    assert counts[~support].sum() == 0, (
        f"drew items of probability 0: {np.flatnonzero(counts * ~support)}"
    )
    if support.sum() > 1:
        expected = probabilities[support] * counts.sum()
        assert expected.min() >= 5, "test design: too few draws for a chi-square test"
        pvalue = stats.chisquare(counts[support], expected).pvalue
        assert pvalue > threshold, (
            f"counts {counts[support]} vs expected {expected}: p = {pvalue:.2e}"
        )
