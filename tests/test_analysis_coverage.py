"""Tests of plots/bootstrap_coverage.py, the simulation behind plots/README.md's statement that
the 95% percentile bootstrap intervals cover less than 95% at the sweep's seed counts."""

import numpy as np
import pytest
import scipy.stats
from test_analysis import PLOTS

from plots.bootstrap_coverage import DISTRIBUTIONS, SEEDS, coverage, draw, true_iqm


@pytest.mark.parametrize("name", DISTRIBUTIONS)
def test_true_iqm_is_the_trimmed_mean_of_a_large_sample(name):
    sample = draw(DISTRIBUTIONS[name], 1_000_000, np.random.default_rng(0))
    assert true_iqm(DISTRIBUTIONS[name]) == pytest.approx(
        scipy.stats.trim_mean(sample, 0.25), abs=0.03
    )
    assert true_iqm(DISTRIBUTIONS["normal"]) == pytest.approx(0.0, abs=1e-12)


def test_the_percentile_bootstrap_under_covers_at_five_seeds_and_less_with_more():
    normal, bimodal = DISTRIBUTIONS["normal"], DISTRIBUTIONS["bimodal"]
    assert 0.87 < coverage(normal, 5, trials=500, reps=500) < 0.93  # nominal: 0.95
    assert coverage(bimodal, 5, trials=500, reps=500) < 0.88
    assert coverage(normal, 40, trials=300, reps=500) > 0.92  # nearer 0.95 with more seeds


def test_the_readme_quotes_the_coverage_for_the_sweeps_seed_counts():
    # Every row of the README's table is a row of the generated table, and none is left out.
    text = (PLOTS / "README.md").read_text()
    assert "python -m plots bootstrap-coverage" in text
    made = (PLOTS.parent / "results" / "bootstrap_coverage" / "coverage.md").read_text()
    rows = [line for line in made.splitlines() if line.startswith("| ") and "±" in line]
    assert len(rows) == 2 * len(SEEDS)
    for n in SEEDS:
        assert f"| {n} | normal |" in text and f"| {n} | bimodal |" in text
    for row in rows:
        assert row in text.splitlines(), row
