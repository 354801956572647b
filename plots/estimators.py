"""The estimators of Agarwal et al. (2021), "Deep RL at the Edge of the Statistical Precipice",
with the definitions of their library rliable (`rliable/metrics.py`, `rliable/library.py`),
written on numpy and scipy (rliable 1.2.0 does not import with pandas 3).

Scores come per task: a list holding, for each task, an array with one row per run (seed).
Tasks may have different numbers of runs.

- `iqm`, `pooled_iqm`: the interquartile mean, the mean of the middle 50% of the scores, 25%
  trimmed from each end (rliable's `aggregate_iqm`: `scipy.stats.trim_mean(scores, 0.25)` over
  all runs of all tasks). It ignores the outliers a mean follows and, unlike the median, uses
  half the runs.
- `probability_of_improvement`: P(X > Y), the chance that a run of X scores higher than a run of
  Y, ties counting one half: the Mann-Whitney U statistic divided by n m (rliable's
  `probability_of_improvement`, averaged over tasks).
- `stratified_bootstrap_ci`: a percentile bootstrap confidence interval in which every task's runs
  are resampled with replacement on their own (the tasks are the strata), so each resample has
  the same tasks with the same numbers of runs (rliable's `StratifiedBootstrap`, and
  `StratifiedIndependentBootstrap` when the statistic takes two algorithms' scores).
  `bootstrap_replicates` gives the replicates themselves, for what an interval does not say
  (the fraction of replicates above 0).
"""

import numpy as np


def iqm(scores, axis=None):
    """Interquartile mean: the mean of the scores left after cutting floor(n / 4) of the n scores
    from each end (for n < 4, the plain mean). This is `scipy.stats.trim_mean(scores, 0.25)`,
    written on numpy because that function takes half a millisecond a call in scipy 1.17.

    With axis=None the scores are flattened first; otherwise one IQM per position along the
    other axes, e.g. axis=0 of a (seeds, evaluations) array gives a curve.
    """
    scores = np.asarray(scores, dtype=float)
    if axis is None:
        scores, axis = scores.ravel(), 0
    n = scores.shape[axis]
    kept = np.sort(scores, axis=axis).take(range(n // 4, n - n // 4), axis=axis)
    return kept.mean(axis=axis)


def pooled_iqm(tasks, axis=0):
    """IQM of all runs of all tasks together (rliable's `aggregate_iqm`): `tasks` is a list of
    per-task arrays with the runs along `axis`."""
    return iqm(np.concatenate(tasks, axis=axis), axis=axis)


def pooled_mean(tasks, axis=0):
    """Mean of all runs of all tasks together; of scores that are 0 or 1, the fraction of runs
    that score 1."""
    return np.concatenate(tasks, axis=axis).mean(axis=axis)


def probability_of_improvement(x, y, axis=0):
    """P(X > Y) on one task: the fraction of pairs (run of X, run of Y) in which X scores higher,
    a tie counting one half. This is the Mann-Whitney U statistic of X divided by n m. For
    identical samples it is exactly 1/2, the value rliable sets for that case by hand. The runs
    lie along `axis` of x and y.
    """
    x = np.expand_dims(np.asarray(x, dtype=float), axis + 1)  # runs of X along axis
    y = np.expand_dims(np.asarray(y, dtype=float), axis)  # runs of Y along axis + 1
    return np.mean((x > y) + 0.5 * (x == y), axis=(axis, axis + 1))


def average_probability_of_improvement(tasks_x, tasks_y, axis=0):
    """P(X > Y) per task, averaged over the tasks (each task counts the same)."""
    pairs = zip(tasks_x, tasks_y, strict=True)
    return np.mean([probability_of_improvement(x, y, axis) for x, y in pairs], axis=0)


def resample(tasks, reps, rng):
    """`reps` stratified bootstrap resamples at once: each task's runs drawn with replacement, as
    many as it has, independently of the other tasks. A task of shape (runs, ...) becomes
    (reps, runs, ...)."""
    return [scores[rng.integers(len(scores), size=(reps, len(scores)))] for scores in tasks]


def bootstrap_replicates(statistic, *samples, reps=2000, seed=0):
    """`statistic` on `reps` stratified bootstrap resamples of `samples`, one replicate per row:
    each sample is a list of per-task arrays with the runs along axis 0, and every sample and
    every task is resampled on its own (`resample`). The statistic takes `axis`, the axis of
    the runs (1 here: the replicate axis comes first)."""
    rng = np.random.default_rng(seed)
    samples = [[np.asarray(scores, dtype=float) for scores in tasks] for tasks in samples]
    return statistic(*(resample(tasks, reps, rng) for tasks in samples), axis=1)


def stratified_bootstrap_ci(statistic, *samples, reps=2000, size=0.95, seed=0):
    """(point estimate, low, high): `statistic(*samples)` and its percentile bootstrap CI.

    Each sample is a list of per-task arrays with the runs along axis 0, e.g. one algorithm's
    scores. Every sample and every task is resampled on its own (`bootstrap_replicates`). The
    statistic takes `axis`, the axis of the runs: 0 for the data, 1 for the resamples, which
    carry the replicate axis in front. It may return an array (a curve): the interval is then
    pointwise. low and high are the (1 - size) / 2 and (1 + size) / 2 quantiles of the
    replicates. The seed makes the interval reproducible and independent of what was computed
    before it.
    """
    samples = [[np.asarray(scores, dtype=float) for scores in tasks] for tasks in samples]
    replicates = bootstrap_replicates(statistic, *samples, reps=reps, seed=seed)
    low, high = np.percentile(replicates, [50 * (1 - size), 50 * (1 + size)], axis=0)
    return statistic(*samples, axis=0), low, high
