"""The figures of the reports: the learning curves of every task, the fraction of runs that had
reached each task's threshold, and what each variant replayed on one task. Every line is the
interquartile mean (IQM) across seeds (for the fraction reached: the mean of 0 and 1); the
shading is its pointwise 95% percentile bootstrap confidence interval (nominal), the seeds
resampled with replacement."""

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from plots import cli
from plots.estimators import pooled_iqm, pooled_mean, stratified_bootstrap_ci
from plots.run_folders import episodes_finished

matplotlib.use("Agg")  # files only, no display needed

# progress.csv columns drawn over training in replay_diagnostics.png: (column, axis label, scale).
DIAGNOSTIC_PANELS = [
    ("replay_age", "replayed age (environment steps)", "linear"),
    ("replay_abs_td", "replayed |TD error|", "log"),
    ("max_priority", "running max priority (a new transition's)", "log"),
    ("ess", "effective sample size of the weights", "linear"),
]
BINS = 30  # replay diagnostics: per run, the mean of the episodes ending in each of 30 bins
EPISODE_POINTS = 50  # learning curves over episodes: the grid they are interpolated onto


def save(fig, path, dpi=110):
    """The figure as a PNG, written whole or not at all (cli.written), then closed."""
    cli.written(path, lambda part: fig.savefig(part, dpi=dpi, format="png"))
    plt.close(fig)


def color(script, labels):
    """One fixed color per variant, the same in every panel."""
    return f"C{list(labels).index(script)}" if script in labels else None


def draw(ax, x, curves, label, line_color, reps, seed, statistic=pooled_iqm, steps=False):
    """`statistic` (the IQM) of `curves` (one row per seed) with its 95% CI band; no band for
    one seed, which resampling only gives back. `steps`: drawn as a step function."""
    point, low, high = stratified_bootstrap_ci(statistic, [curves], reps=reps, seed=seed)
    seeds = f"{len(curves)} seed{'s' * (len(curves) > 1)}"
    drawstyle = "steps-post" if steps else "default"
    ax.plot(x, point, color=line_color, label=f"{label} ({seeds})", drawstyle=drawstyle)
    if len(curves) > 1:
        step = "post" if steps else None
        ax.fill_between(x, low, high, color=line_color, alpha=0.2, step=step)


def step_curves(runs):
    """(evaluation steps, returns with one row per seed) over the evaluations all runs have."""
    length = min(len(run.evals["global_step"]) for run in runs)
    returns = np.stack([run.evals["eval_return_mean"][:length] for run in runs])
    return runs[0].evals["global_step"][:length], returns


def episode_curves(runs):
    """The returns against training episodes: each run's evaluations placed at the number of
    episodes finished by then, interpolated linearly onto one grid of episode counts that every
    run covers. Returns (grid, returns with one row per seed), or None if they share no range."""
    series = []
    for run in runs:
        episodes = episodes_finished(run, run.evals["global_step"])
        last = np.append(episodes[1:] > episodes[:-1], True)  # one evaluation per episode count
        series.append((episodes[last], run.evals["eval_return_mean"][last]))
    start, stop = max(e[0] for e, _ in series), min(e[-1] for e, _ in series)
    if start >= stop:
        return None
    grid = np.linspace(start, stop, EPISODE_POINTS)
    return grid, np.stack([np.interp(grid, episodes, returns) for episodes, returns in series])


def learning_curves(pools, thresholds, labels, path, reps, seed):
    """Evaluation return against environment steps (top row) and training episodes (bottom row),
    one column per task, the variants on one axis, the task's threshold dashed."""
    fig, axes = plt.subplots(2, len(pools), figsize=(5 * len(pools), 7.5), squeeze=False)
    for (top, bottom), (env_id, runs_by_script) in zip(axes.T, pools.items()):
        for script, runs in runs_by_script.items():
            style = labels.get(script, script), color(script, labels), reps, seed
            draw(top, *step_curves(runs), *style)
            by_episode = episode_curves(runs)
            if by_episode is not None:
                draw(bottom, *by_episode, *style)
        for ax, xlabel in [(top, "environment steps"), (bottom, "training episodes")]:
            if env_id in thresholds:
                ax.axhline(thresholds[env_id], color="gray", ls="--", lw=1, label="threshold")
            ax.set(title=env_id, xlabel=xlabel, ylabel="evaluation return")
            ax.legend(fontsize=8)
    # wrap: a figure of one panel is narrower than its title
    fig.suptitle("Evaluation return: IQM across seeds, shaded: 95% bootstrap CI", wrap=True)
    fig.tight_layout()
    save(fig, path)


def threshold_reached(curves, labels, path, reps, seed):
    """Per task (one panel each), the fraction of each variant's runs that had reached the
    threshold by each evaluation: `curves` is {env_id: (threshold, {script: (steps, reached)})},
    `reached` a 0/1 array with one row per seed (analyze.reach_curves)."""
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3.8), squeeze=False)
    for ax, (env_id, (threshold, by_script)) in zip(axes[0], curves.items()):
        for script, (steps, reached) in by_script.items():
            style = labels.get(script, script), color(script, labels), reps, seed
            draw(ax, steps, reached, *style, statistic=pooled_mean, steps=True)
        ax.set(
            title=f"{env_id}: return {threshold:,} or more",
            xlabel="environment steps",
            ylabel="fraction of runs that reached it",
            ylim=(-0.03, 1.03),
        )
        ax.legend(fontsize=8)
    fig.suptitle(
        "Runs that have reached the threshold (Kaplan-Meier: a run that never does is censored "
        "at the budget); shaded: 95% percentile bootstrap CI (nominal)",
        wrap=True,
    )
    fig.tight_layout()
    save(fig, path)


def binned(run, column, edges):
    """Per bin of environment steps, the mean of a progress.csv column over the episodes that
    ended in it (NaN for a bin with none)."""
    steps, values = run.progress["global_step"], run.progress[column]
    logged = np.isfinite(values)
    which = np.clip(np.digitize(steps[logged], edges) - 1, 0, len(edges) - 2)
    sums = np.bincount(which, values[logged], minlength=len(edges) - 1)
    counts = np.bincount(which, minlength=len(edges) - 1)
    return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def diagnostic_panel(ax, runs_by_script, column, ylabel, scale, labels, reps, seed):
    """One progress.csv column over training, one line per variant that logs it."""
    for script, runs in runs_by_script.items():
        if not all(column in run.progress for run in runs):
            continue
        edges = np.linspace(0, runs[0].config["total_timesteps"], BINS + 1)
        curves = np.stack([binned(run, column, edges) for run in runs])
        full = np.isfinite(curves).all(axis=0)  # bins where every seed has a value
        centers = (edges[:-1] + edges[1:]) / 2
        if full.any():
            line_color = color(script, labels)
            draw(
                ax,
                centers[full],
                curves[:, full],
                labels.get(script, script),
                line_color,
                reps,
                seed,
            )
    if not ax.lines:
        ax.text(0.5, 0.5, f"no run logs {column}", ha="center", transform=ax.transAxes)
    else:
        ax.legend(fontsize=8)
        ax.set_yscale(scale)
    ax.set(title=ylabel, xlabel="environment steps", ylabel=ylabel)


def replay_count_panel(ax, runs_by_script, labels):
    """The replay-count histograms at the end: the fraction of stored transitions replayed
    exactly k times, all seeds together, and the mean k in the legend."""
    for script, runs in runs_by_script.items():
        tables = [run.replay_counts for run in runs if run.replay_counts is not None]
        if not tables:
            continue
        replays = np.concatenate([t[:, 0] for t in tables]).astype(int)
        transitions = np.bincount(replays, np.concatenate([t[:, 1] for t in tables]))
        k = np.flatnonzero(transitions)
        mean = (k * transitions[k]).sum() / transitions.sum()
        label = f"{labels.get(script, script)}: mean {mean:.1f} replays"
        fraction = transitions[k] / transitions.sum()
        ax.plot(k, fraction, marker=".", lw=1, color=color(script, labels), label=label)
    if ax.lines:
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no run has replay_counts.csv", ha="center", transform=ax.transAxes)
    ax.set(
        title="replay counts at the end", xlabel="times replayed", ylabel="fraction of transitions"
    )


def replay_diagnostics(runs_by_script, env_id, labels, path, reps, seed):
    """For one task: replayed age, replayed |TD error|, the running max priority and effective
    sample size over training, the variants side by side on each axis, and the replay-count
    histograms."""
    fig, axes = plt.subplots(1, len(DIAGNOSTIC_PANELS) + 1, figsize=(25, 4.2))
    for ax, (column, ylabel, scale) in zip(axes, DIAGNOSTIC_PANELS):
        diagnostic_panel(ax, runs_by_script, column, ylabel, scale, labels, reps, seed)
    replay_count_panel(axes[-1], runs_by_script, labels)
    fig.suptitle(
        f"{env_id}: what each variant replayed (per episode, the mean over its updates; "
        "IQM across seeds, shaded: 95% bootstrap CI)"
    )
    fig.tight_layout()
    save(fig, path)


def first_with_diagnostics(pools):
    """The first task (in order) with a run that logs the replay diagnostics, or None."""
    for env_id, runs_by_script in pools.items():
        if any("replay_age" in r.progress for runs in runs_by_script.values() for r in runs):
            return env_id
    return None
