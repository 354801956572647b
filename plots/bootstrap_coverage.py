"""How often the analysis's intervals hold the true value at the sweep's seed counts: a simulation.

The intervals of results.md are 95% percentile bootstrap intervals of the IQM across seeds
(estimators.stratified_bootstrap_ci, as rliable computes them). 95% is their nominal level, what
they would cover with many seeds; with few, a percentile interval is too narrow. This draws
`--trials` samples of n scores from a known distribution, computes each sample's interval with
the analysis's own function and `--reps` resamples, and counts how often the interval holds the
distribution's IQM: normal scores, and bimodal ones, like a task on which some seeds learn and
the others fail.

    python -m plots bootstrap-coverage --out results/bootstrap_coverage

writes coverage.md: the coverage for n = 5 and 10 (the seeds of the long and the short tasks)
with its standard error; plots/README.md quotes it.
"""

import os

import numpy as np
from scipy.optimize import brentq
from scipy.stats import norm

from plots import cli
from plots.estimators import pooled_iqm, stratified_bootstrap_ci

SEEDS = (5, 10)
# Mixtures of normals of standard deviation 1: (weights, means). The bimodal one is like a task
# where 3 seeds in 10 learn and the others fail.
DISTRIBUTIONS = {"normal": ((1.0,), (0.0,)), "bimodal": ((0.7, 0.3), (0.0, 10.0))}


def draw(mixture, n, rng):
    """n scores from a mixture: each from a component chosen by its weight."""
    weights, means = mixture
    return rng.normal(size=n) + np.asarray(means)[rng.choice(len(weights), size=n, p=weights)]


def true_iqm(mixture):
    """The mixture's IQM: its mean between its 25% and 75% quantiles, a and b, i.e.
    2 E[X; a < X < b], which for a normal of mean m is m (Φ(b - m) - Φ(a - m)) + φ(a - m) -
    φ(b - m)."""
    weights, means = mixture

    def cdf(x):
        return sum(w * norm.cdf(x - m) for w, m in zip(weights, means))

    low, high = min(means) - 10, max(means) + 10
    a, b = (brentq(lambda x, q=q: cdf(x) - q, low, high) for q in (0.25, 0.75))
    part = sum(
        w * (m * (norm.cdf(b - m) - norm.cdf(a - m)) + norm.pdf(a - m) - norm.pdf(b - m))
        for w, m in zip(weights, means)
    )
    return 2 * part


def coverage(mixture, n, trials, reps, seed=0):
    """The fraction of `trials` samples of n scores from `mixture` whose 95% percentile
    bootstrap interval of the IQM, as the analysis computes it, holds the mixture's IQM."""
    rng, truth = np.random.default_rng(seed), true_iqm(mixture)
    hits = 0
    for trial in range(trials):
        sample = [draw(mixture, n, rng)]
        _, low, high = stratified_bootstrap_ci(pooled_iqm, sample, reps=reps, seed=trial)
        hits += low <= truth <= high
    return hits / trials


def main(argv):
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default="results/bootstrap_coverage", help="folder for coverage.md"
    )
    parser.add_argument("--trials", type=int, default=4000, help="samples per cell")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples per interval")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.reps < 1:
        cli.fail("--trials and --reps must be at least 1")
    cli.make_out(args.out)
    lines = [
        "# How often the nominal 95% interval holds the true IQM",
        "",
        f"Made by `{cli.command_line('bootstrap-coverage', argv)}`: {args.trials} samples a cell, "
        f"{args.reps} resamples an interval.",
        "",
        "| seeds | distribution | coverage of the nominal 95% interval |",
        "|---:|---|---:|",
    ]
    for n in SEEDS:
        for name, mixture in DISTRIBUTIONS.items():
            covered = coverage(mixture, n, args.trials, args.reps)
            error = np.sqrt(covered * (1 - covered) / args.trials)
            lines.append(f"| {n} | {name} | {covered:.1%} ± {error:.1%} |")
    print("\n".join(lines[4:]))
    cli.write_text(os.path.join(args.out, "coverage.md"), "\n".join(lines) + "\n")
