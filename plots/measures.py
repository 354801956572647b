"""What a run scored, and how a number reads in a table: the variants' labels and order, the
tasks' thresholds, the paper's reported numbers, the per-run measures (final return, AUC, drop
below best, when a threshold was first reached), and a cell `IQM [low, high]` with its
interval."""

import numpy as np

from plots.estimators import average_probability_of_improvement, pooled_iqm, stratified_bootstrap_ci
from plots.run_folders import episodes_finished, pool_by


VARIANTS = {
    "ddpg_uniform": "uniform",
    "ddpg_per_proportional": "PER, proportional",
    "ddpg_per_rank": "PER, rank-based",
}


BASELINE = "ddpg_uniform"


# What the paper reports for its three locomotion tasks: Table 1's maximum average return and, in
# brackets there, the training episode it came at, for PER-DDPG ("per") and for DDPG ("ddpg");
# and the average return Sec. 3.2 says PER reaches (None where it gives none). Its HalfCheetah
# episodes were 500 steps long for the first 500, then 2,000.
PAPER = {
    "HalfCheetah-v5": {"per": (21000, 500), "ddpg": (7490, 600), "per_average": None},
    "Hopper-v5": {"per": (4400, 1600), "ddpg": (2604, 965), "per_average": 2000},
    "Walker2d-v5": {"per": (6900, 4200), "ddpg": (3626, 2125), "per_average": 800},
}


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
        PAPER["Hopper-v5"]["per_average"],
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


# progress.csv columns summarised per run over the second half of training: (column, heading).
DIAGNOSTICS = [
    ("replay_age", "replayed age (steps)"),
    ("replay_abs_td", "replayed \\|TD error\\|"),
    ("ess", "ESS of the weights"),
    ("mean_weight", "mean weight"),
]


# progress.csv columns read at the end of training: the running maximum priority, the one each
# new transition enters with (an |TD error|; |TD error| + eps for proportional).
END_DIAGNOSTICS = [("max_priority", "max priority at the end")]


# progress.csv columns read as their largest magnitude over the run: (record key, column,
# heading). Each is an episode's mean over its updates.
RUN_MAXIMA = [
    ("largest_q", "q_value", "largest \\|Q\\|"),  # the critic's mean Q on the replayed batches
    # the critic loss; PER's weights are at most 1, so its loss is at most the unweighted one
    ("largest_loss", "qf_loss", "largest critic loss"),
]


def second_half_mean(run, column):
    """Mean of a progress.csv column over the episodes ending in the second half of training,
    NaN where the run does not log it."""
    if column not in run.progress:
        return np.nan
    values = run.progress[column]
    keep = (run.progress["global_step"] > run.config["total_timesteps"] / 2) & np.isfinite(values)
    return float(np.mean(values[keep])) if keep.any() else np.nan


def last_logged(run, column):
    """The value of a progress.csv column at the run's last episode, NaN where the run does not
    log it (the PER scripts write max_priority on every row)."""
    return float(run.progress[column][-1]) if column in run.progress else np.nan


def largest(run, column):
    """The largest magnitude of a progress.csv column over the run (one value per episode), NaN
    where the run logs none."""
    if column not in run.progress:
        return np.nan
    values = np.abs(run.progress[column])
    return float(np.max(values[np.isfinite(values)])) if np.isfinite(values).any() else np.nan


def run_record(run, threshold):
    """Every per-run number of the tables."""
    record = {"final": final_return(run), "auc": area_under_curve(run), "drop": mean_drop(run)}
    record["best"] = float(np.max(run.evals["eval_return_mean"]))
    record["trained"] = episodes_trained(run)
    if threshold is not None:
        record["steps"], record["episodes"], record["reached"] = first_reach(run, threshold)
    for column, _ in DIAGNOSTICS:
        record[column] = second_half_mean(run, column)
    for column, _ in END_DIAGNOSTICS:
        record[column] = last_logged(run, column)
    for key, column, _ in RUN_MAXIMA:
        record[key] = largest(run, column)
    return record


def records_by_task(pools):
    """{env_id: {script: [run_record per seed]}}."""
    return {
        env_id: {
            script: [run_record(run, THRESHOLDS.get(env_id, (None,))[0]) for run in runs]
            for script, runs in scripts.items()
        }
        for env_id, scripts in pools.items()
    }


def iqm_ratio(per, uniform, axis=0):
    """IQM of PER's values over IQM of uniform's (one task each: the estimator's task lists)."""
    return pooled_iqm(per, axis=axis) / pooled_iqm(uniform, axis=axis)


def pools_by_task(runs):
    """({env_id: {script: runs}} in table order, [(path, reason) for each run left out]): the
    usable runs pooled per task and script (run_folders.pool_by)."""
    pools, left_out = pool_by(runs, lambda run: (run.env_id, run.script))
    by_task = {}
    for (env_id, script), pooled in pools.items():
        by_task.setdefault(env_id, {})[script] = pooled
    return in_order(by_task), left_out
