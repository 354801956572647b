"""What a run scored, and how a number reads in a table: the variants' labels and order, the
tasks' thresholds, the per-run measures (final return, AUC, drop below best, when a threshold
was first reached), and a cell `IQM [low, high]` with its interval."""

import numpy as np

from plots.estimators import average_probability_of_improvement, pooled_iqm, stratified_bootstrap_ci
from plots.run_folders import episodes_finished


VARIANTS = {
    "ddpg_uniform": "uniform",
    "ddpg_per_proportional": "PER, proportional",
    "ddpg_per_rank": "PER, rank-based",
}


BASELINE = "ddpg_uniform"


# The return a run must first reach, per task, for "steps / episodes to threshold", and why.
THRESHOLDS = {
    "InvertedPendulum-v5": (
        900,
        "90% of the maximum, 1000: the pole stays up in (nearly) every evaluation episode",
    ),
    "InvertedDoublePendulum-v5": (
        9000,
        "96% of the maximum, about 9360: balanced for the whole episode (as in the learning check)",
    ),
    "Hopper-v5": (
        2000,
        "the paper's average for PER (Sec. 3.2); twice the ~1000 that standing still earns",
    ),
    "Walker2d-v5": (
        1500,
        "above the ~1000 that standing still earns (healthy reward 1 a step): it needs walking; "
        "the paper's 800 for PER is reached by standing 800 steps",
    ),
    "HalfCheetah-v5": (
        3000,
        "a forward speed of about 3 a step over the 1000 steps (no healthy reward); about a third "
        "of published DDPG returns at 1M steps (8577, 10374)",
    ),
}


FINAL_EVALS = 3  # the final return is the mean of a run's last 3 evaluations


def in_order(pools):
    """The pools with the tasks sorted and each task's variants in table order: uniform,
    proportional, rank, then any other script by name."""
    rank = {script: i for i, script in enumerate(VARIANTS)}
    return {
        env_id: dict(
            sorted(pools[env_id].items(), key=lambda item: (rank.get(item[0], 9), item[0]))
        )
        for env_id in sorted(pools)
    }


def final_return(run):
    """Mean return of the run's last FINAL_EVALS evaluations."""
    return float(np.mean(run.evals["eval_return_mean"][-FINAL_EVALS:]))


def area_under_curve(run):
    """The area under the evaluation curve divided by its length: the mean evaluation return over
    the run, each evaluation weighing the same (they are evenly spaced)."""
    return float(np.mean(run.evals["eval_return_mean"]))


def mean_drop(run):
    """Stability: the mean, over the evaluations, of how far each lies below the best before it
    (0 for a curve that never falls)."""
    returns = run.evals["eval_return_mean"]
    return float(np.mean(np.maximum.accumulate(returns) - returns))


def episodes_trained(run):
    """How many training episodes the run finished (progress.csv has a row per episode)."""
    return float(len(run.progress["global_step"]))


def first_reach(run, threshold):
    """(steps, episodes, reached): when the evaluation return first reached `threshold`. A run
    that never reaches it counts as its whole budget: total_timesteps and all its episodes."""
    hits = np.flatnonzero(run.evals["eval_return_mean"] >= threshold)
    if len(hits) == 0:
        return float(run.config["total_timesteps"]), episodes_trained(run), False
    step = run.evals["global_step"][hits[0]]
    return float(step), float(episodes_finished(run, step)), True


def estimate(statistic, *samples, reps, seed):
    """(point, CI low, CI high) of `statistic(*samples)`, each sample a list of tasks' runs. The
    CI is the 95% stratified bootstrap, except for a sample of one run in every task: resampling
    one run gives it back every time, so its interval would be a point. Low and high are then
    NaN."""
    if any(all(len(task) == 1 for task in sample) for sample in samples):
        return float(statistic(*samples)), np.nan, np.nan
    return tuple(map(float, stratified_bootstrap_ci(statistic, *samples, reps=reps, seed=seed)))


def summarize(values, reps, seed):
    """(IQM across seeds, CI low, CI high) of per-run values, or None when none is finite (one
    task: the only stratum)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return None
    return estimate(pooled_iqm, [values], reps=reps, seed=seed)


def cell(summary, digits=0):
    """'IQM [low, high]' with thousands separators, 'IQM (no CI: 1 seed)', or 'n/a'."""
    if summary is None:
        return "n/a"
    point, low, high = summary
    if np.isnan(low):
        return f"{point:,.{digits}f} (no CI: 1 seed)"
    return f"{point:,.{digits}f} [{low:,.{digits}f}, {high:,.{digits}f}]"


def improvement_cell(per_tasks, uniform_tasks, reps, seed):
    """'P [low, high]': PER's probability of improvement over uniform, averaged over the given
    tasks, with its 95% CI (seeds resampled per task and per variant independently)."""
    interval = estimate(
        average_probability_of_improvement, per_tasks, uniform_tasks, reps=reps, seed=seed
    )
    return cell(interval, digits=2)
