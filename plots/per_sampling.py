"""Teaching figure: what rank-based prioritized replay samples, and how it reweights.

    python -m plots per-sampling --out results/per_sampling

Left: the probability of sampling the transition of rank k (rank 1 has the largest |TD error|),
P(k) = k^-α / Σ_j j^-α over a buffer of N transitions (Schaul et al. 2016, Sec. 3.3), for a few
α: α = 0 is uniform replay, and larger α puts more of the batch on the top ranks.

Right: the importance-sampling weight that corrects for it, w(k) = (N P(k))^-β, divided by its
largest value over all ranks (the rank that is sampled least, k = N), for several β at the
paper's α = 0.7. The ratio is w(k) / w(N) = (P(N) / P(k))^β = (k / N)^(αβ): the often-sampled
top ranks get small weights, and β = 1 corrects the bias in full. (The scripts divide by the
largest weight in each minibatch instead, Algorithm 1 line 14, which scales every weight of a
batch by the same factor.)
"""

import os

import matplotlib.pyplot as plt
import numpy as np

from plots import cli, figures

ALPHAS = [0.0, 0.5, 0.7, 1.0]
BETAS = [0.0, 0.4, 0.5, 0.7, 1.0]
WEIGHT_ALPHA = 0.7  # the paper's α for the rank-based variant


def rank_probabilities(n, alpha):
    """P(k) = k^-α / Σ_j j^-α for the ranks k = 1..n."""
    priorities = np.arange(1, n + 1, dtype=float) ** -alpha
    return priorities / priorities.sum()


def importance_weights(probabilities, beta):
    """w = (N P)^-β divided by its largest value, so the largest weight is 1."""
    weights = (len(probabilities) * probabilities) ** -beta
    return weights / weights.max()


def main(argv):
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="transitions in the buffer (N)")
    parser.add_argument("--out", default="results/per_sampling", help="folder for per_sampling.png")
    args = parser.parse_args(argv)
    if args.n < 100:
        cli.fail(f"--n must be at least 100 (the top 1% of ranks), got {args.n}")
    cli.make_out(args.out)
    ranks = np.arange(1, args.n + 1)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for alpha in ALPHAS:
        probabilities = rank_probabilities(args.n, alpha)
        top = probabilities[: args.n // 100].sum()
        left.loglog(ranks, probabilities, label=f"α = {alpha}: top 1% of ranks get {top:.0%}")
    left.set(
        title=f"Sampling probability, N = {args.n:,}",
        xlabel="rank k (1 = largest |TD error|)",
        ylabel="P(k) = k^-α / Σ j^-α",
    )
    left.legend(fontsize=8)
    probabilities = rank_probabilities(args.n, WEIGHT_ALPHA)
    for beta in BETAS:
        right.semilogx(ranks, importance_weights(probabilities, beta), label=f"β = {beta}")
    right.set(
        title=f"Importance weight, α = {WEIGHT_ALPHA}, N = {args.n:,}",
        xlabel="rank k (1 = largest |TD error|)",
        ylabel="(N P(k))^-β / max over ranks",
    )
    right.legend(fontsize=8, title="β anneals from β0 to 1")
    fig.tight_layout()
    figures.save(fig, os.path.join(args.out, "per_sampling.png"), dpi=120)
