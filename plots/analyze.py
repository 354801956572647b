"""Every figure and number of the comparison of the three scripts, from their run folders.

    python -m plots analyze sweep/paper --out results/paper
    python -m plots analyze sweep/paper sweep/seeds_6-10 --env-ids Hopper-v5 Walker2d-v5

Writes into --out (default: _analysis inside the first folder given), for the tasks --env-ids
names (default: all):

- results.md: per task and variant, each with a 95% confidence interval (a percentile bootstrap,
  nominal: at 5 seeds it covers less), the final return, the area under the evaluation curve, the
  stability, the steps and episodes needed to reach the task's threshold (THRESHOLDS), the
  probability that each PER variant beats uniform (and is steadier), the paper's own measures
  (its Table 1's maximum average return; PER's episodes to the threshold over uniform's) beside
  the numbers the paper reports and how many runs trained for as many episodes, the fraction of
  runs that had reached the threshold by quarters of the budget, and what each variant replayed
  (the replay diagnostics of progress.csv), then each run's own numbers; a warning first if a
  task's variants ran with different flags, or ran without provenance;
- learning_curves.png: evaluation return against environment steps and against training
  episodes, one column per task (figures.py);
- threshold_reached.png: the fraction of runs that had reached the threshold at each
  evaluation, one panel per task with a threshold (figures.py);
- replay_diagnostics.png: for one task (--diagnostics-env), replayed age, replayed |TD error|,
  effective sample size over training and the replay-count histograms (figures.py).

Which runs are pooled and which are refused is decided in run_folders.py, the estimators (IQM,
stratified bootstrap, probability of improvement) are in estimators.py, and plots/README.md says
what each number means. Bad input prints one line on stderr and exits with code 2.
"""

import json
import os
import sys

import numpy as np

from plots import cli, figures
from plots.estimators import pooled_mean
from plots.measures import (
    BASELINE,
    DIAGNOSTICS,
    END_DIAGNOSTICS,
    FINAL_EVALS,
    PAPER,
    RUN_MAXIMA,
    THRESHOLDS,
    VARIANTS,
    cell,
    estimate,
    improvement_cell,
    iqm_ratio,
    pools_by_task,
    records_by_task,
    summarize,
)
from plots.run_folders import episodes_finished

MIN_SEEDS = 5  # default of --min-seeds: the fewest seeds a task of the paper grid gets
REACHED_AT = (0.25, 0.5, 0.75, 1.0)  # the fractions of the budget of the "reached" table


def task_table(env_id, runs_by_script, records, reps, seed):
    """The markdown table of one task: one row per variant."""
    threshold = THRESHOLDS.get(env_id, (None,))[0]
    budget = next(iter(runs_by_script.values()))[0].config["total_timesteps"]
    heading = f"### {env_id}: {budget:,} steps, threshold "
    heading += f"{threshold:,}" if threshold is not None else "none (task not in THRESHOLDS)"
    columns = ["variant", "seeds", "final return", "AUC (mean eval return)", "drop below best"]
    if threshold is not None:
        columns += ["steps to threshold", "episodes to threshold", "reached"]
    rule = "|---" + "|---:" * (len(columns) - 1) + "|"
    lines = [heading, "", "| " + " | ".join(columns) + " |", rule]
    for script in records:
        rows = records[script]
        cells = [VARIANTS.get(script, script), str(len(rows))]
        for key in ["final", "auc", "drop"] + ["steps", "episodes"] * (threshold is not None):
            cells.append(cell(summarize([r[key] for r in rows], reps, seed)))
        if threshold is not None:
            cells.append(f"{sum(r['reached'] for r in rows)}/{len(rows)}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# The columns of the improvement table: (record key, sign, heading). The sign makes "higher is
# better" hold for each: a smaller drop below the best is a steadier run.
IMPROVEMENT_COLUMNS = [
    ("final", 1, "P(PER > uniform), final return"),
    ("auc", 1, "P(PER > uniform), AUC"),
    ("drop", -1, "P(PER steadier), drop below best"),
]


def fewest_seeds(task_records, script):
    """The smaller of the seed counts of `script` and of uniform on one task."""
    return min(len(task_records[script]), len(task_records[BASELINE]))


def improvement_table(records, reps, seed, min_seeds):
    """P(PER > uniform) per task and over all tasks, on the final return, on the AUC and on the
    stability (a PER run with a smaller drop below its best counts as better). A task joins the
    'all tasks' row only when both variants have at least `min_seeds` seeds: the tasks count
    the same there, so one task of a single seed would swing the average by itself."""
    lines = [
        "| task | PER variant | seeds (PER, uniform) | "
        + " | ".join(h for _, _, h in IMPROVEMENT_COLUMNS)
        + " |",
        "|---|---|---:" + "|---:" * len(IMPROVEMENT_COLUMNS) + "|",
    ]
    for script in [s for s in VARIANTS if s != BASELINE]:
        tasks = [t for t in sorted(records) if script in records[t] and BASELINE in records[t]]
        pooled = [t for t in tasks if fewest_seeds(records[t], script) >= min_seeds]
        every = (
            "all tasks" if pooled == tasks else f"all {len(pooled)} tasks with {min_seeds}+ seeds"
        )
        rows = [(t, [t]) for t in tasks] + [(every, pooled)] * (len(pooled) > 1)
        for label, chosen in rows:
            counts = [sum(len(records[t][s]) for t in chosen) for s in (script, BASELINE)]
            cells = [label, VARIANTS[script], f"{counts[0]}, {counts[1]}"]
            for key, sign, _ in IMPROVEMENT_COLUMNS:
                per = [sign * np.array([r[key] for r in records[t][script]]) for t in chosen]
                uniform = [sign * np.array([r[key] for r in records[t][BASELINE]]) for t in chosen]
                cells.append(improvement_cell(per, uniform, reps, seed))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) if len(lines) > 2 else "No task has both uniform and a PER variant."


def diagnostics_table(records, reps, seed):
    """What each variant replayed: the DIAGNOSTICS columns over the second half of training,
    the END_DIAGNOSTICS at its end, the RUN_MAXIMA over the whole run."""
    keyed = DIAGNOSTICS + END_DIAGNOSTICS + [(key, heading) for key, _, heading in RUN_MAXIMA]
    whole = {"replay_age"} | {key for key, _, _ in RUN_MAXIMA}  # in the hundreds and up
    logged = [
        (key, heading)
        for key, heading in keyed
        if any(np.isfinite(r[key]) for s in records.values() for rs in s.values() for r in rs)
    ]
    if not logged:
        return "No run logs the replay diagnostics (runs of older scripts): none to show."
    lines = [
        "| task | variant | " + " | ".join(h for _, h in logged) + " |",
        "|---|---" + "|---:" * len(logged) + "|",
    ]
    for env_id in records:
        for script in records[env_id]:
            rows = records[env_id][script]
            cells = [env_id, VARIANTS.get(script, script)]
            for key, _ in logged:
                summary = summarize([r[key] for r in rows], reps, seed)
                cells.append(cell(summary, digits=0 if key in whole else 3))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def mean_curve(runs):
    """(evaluation steps, mean return across seeds at each, mean episodes finished by each) over
    the evaluations that every run has."""
    steps, returns = figures.step_curves(runs)
    episodes = np.mean([episodes_finished(run, steps) for run in runs], axis=0)
    return steps, returns.mean(axis=0), episodes


def episode_ratio_cell(per_rows, uniform_rows, reps, seed):
    """PER's episodes to the threshold over uniform's, as what it is. A run that never reached
    the threshold counts as its whole budget, less than the episodes it would have needed, so
    the IQMs are lower bounds where such runs are: with them on PER's side only the ratio is a
    lower bound ("≥"), on uniform's only an upper bound ("≤"). On both sides, or where fewer
    than half of either side's runs reached the threshold, it is the budget, not a result:
    "n/a" with how many reached it."""
    reached = [sum(r["reached"] for r in rows) for rows in (per_rows, uniform_rows)]
    counts = [len(per_rows), len(uniform_rows)]
    censored = [k < n for k, n in zip(reached, counts)]
    if all(censored) or any(2 * k < n for k, n in zip(reached, counts)):
        return (
            f"n/a: {reached[0]} of {counts[0]} PER runs and {reached[1]} of {counts[1]} "
            "uniform runs reached it"
        )
    per = [np.array([r["episodes"] for r in per_rows])]
    uniform = [np.array([r["episodes"] for r in uniform_rows])]
    summary = estimate(iqm_ratio, per, uniform, reps=reps, seed=seed)
    if any(censored):
        return f"{'≥' if censored[0] else '≤'} {summary[0]:.2f}"
    return cell(summary, digits=2)


def paper_measures_table(pools, records, reps, seed):
    """The paper's own measures, per task and variant: the maximum over the evaluations of the
    return averaged across seeds, where it was (steps, mean episodes), as in its Table 1; the
    episodes each run had trained for at the end; and PER's episodes to the threshold as a
    fraction of uniform's (claim 1: about one half)."""
    lines = [
        "| task | variant | max average return | at step | at episode (mean) "
        "| episodes in the run | episodes to threshold, / uniform's |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for env_id, runs_by_script in pools.items():
        for script, runs in runs_by_script.items():
            steps, returns, episodes = mean_curve(runs)
            best = int(np.argmax(returns))
            ratio = "n/a"
            rows = records[env_id][script]
            baseline = records[env_id].get(BASELINE)
            if script != BASELINE and baseline and "episodes" in rows[0]:
                ratio = episode_ratio_cell(rows, baseline, reps, seed)
            cells = [
                env_id,
                VARIANTS.get(script, script),
                f"{returns[best]:,.0f}",
                f"{steps[best]:,.0f}",
                f"{episodes[best]:,.0f}",
                cell(summarize([row["trained"] for row in rows], reps, seed)),
                ratio,
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paper_numbers_table(pools, records):
    """Beside each variant, what the paper reports for its kind of replay (uniform: DDPG's
    numbers; either PER variant: PER-DDPG's): Table 1's maximum average return and the episode it
    came at, how many of the runs trained for at least that many episodes, and the average return
    of Sec. 3.2 (PER only)."""
    lines = [
        "| task | variant | the paper's max average return | at episode "
        "| runs that trained that long | the paper's average return |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for env_id, runs_by_script in pools.items():
        if env_id not in PAPER:
            continue
        for script in runs_by_script:
            per = script != BASELINE
            best, episode = PAPER[env_id]["per" if per else "ddpg"]
            average = PAPER[env_id]["per_average"] if per else None
            rows = records[env_id][script]
            trained = sum(row["trained"] >= episode for row in rows)
            cells = [env_id, VARIANTS.get(script, script), f"{best:,}", f"{episode:,}"]
            cells += [f"{trained}/{len(rows)}", "n/a" if average is None else f"{average:,}"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) if len(lines) > 2 else "None of these tasks is in the paper's Table 1."


def reached_by(rows, steps):
    """One row per run, one column per step: 1 where the run had reached the threshold by then
    (its first evaluation at or above it), else 0."""
    first = np.array([r["steps"] if r["reached"] else np.inf for r in rows])
    return (first[:, None] <= np.asarray(steps, dtype=float)[None, :]).astype(float)


def reach_curves(pools, records):
    """{env_id: (threshold, {script: (steps, reached_by)})} for the tasks with a threshold: the
    curves start at step 0 and have a point at every evaluation that all runs have."""
    curves = {}
    for env_id, runs_by_script in pools.items():
        if env_id not in THRESHOLDS:
            continue
        by_script = {}
        for script, runs in runs_by_script.items():
            steps = np.concatenate([[0.0], figures.step_curves(runs)[0]])
            by_script[script] = steps, reached_by(records[env_id][script], steps)
        curves[env_id] = THRESHOLDS[env_id][0], by_script
    return curves


def reached_table(pools, records, reps, seed):
    """Per task and variant, the fraction of runs that had reached the threshold by each of
    REACHED_AT of the budget, with its CI."""
    headings = [f"by {fraction:.0%} of the budget" for fraction in REACHED_AT]
    lines = [
        "| task | variant | seeds | " + " | ".join(headings) + " |",
        "|---|---|---:" + "|---:" * len(headings) + "|",
    ]
    for env_id, runs_by_script in pools.items():
        if env_id not in THRESHOLDS:
            continue
        for script, runs in runs_by_script.items():
            rows = records[env_id][script]
            steps = [fraction * runs[0].config["total_timesteps"] for fraction in REACHED_AT]
            reached = reached_by(rows, steps)
            cells = [env_id, VARIANTS.get(script, script), str(len(rows))]
            for column in reached.T:
                summary = estimate(pooled_mean, [column], reps=reps, seed=seed)
                cells.append(cell(summary, digits=2))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) if len(lines) > 2 else "No task has a threshold (THRESHOLDS)."


def unprovenanced_warnings(pools):
    """A line naming the variants whose runs carry no provenance, if any do."""
    bare = [
        f"{env_id} {VARIANTS.get(script, script)}"
        for env_id, runs_by_script in pools.items()
        for script, runs in runs_by_script.items()
        if runs[0].provenance is None
    ]
    if not bare:
        return []
    return [
        f"The runs of {', '.join(bare)} carry no provenance (no record of the code they ran: "
        "they were not made by the sweep, python -m sweep); they are never pooled with runs that "
        "have one"
    ]


def machine_values(run):
    """{package or "cpu": value} that the run's provenance records about where it ran."""
    provenance = run.provenance or {}
    values = dict(provenance.get("versions") or {})
    if "cpu" in provenance:
        values["cpu"] = provenance["cpu"]
    return values


def machine_differences(pools):
    """One line naming the pooled runs that ran with different package versions or CPU
    models (not a reason to refuse them), or None if none did. The (task, variant) pools that
    differ in the same way share one clause."""
    found = {}  # what differs: the pools it differs in
    for env_id, runs_by_script in pools.items():
        for script, runs in runs_by_script.items():
            values = [machine_values(run) for run in runs]
            keys = sorted(set().union(*values))
            differing = {
                key: sorted({str(v.get(key, "not recorded")) for v in values}) for key in keys
            }
            differing = {key: vs for key, vs in differing.items() if len(vs) > 1}
            if differing:
                what = "; ".join(f"{key} {', '.join(vs)}" for key, vs in differing.items())
                found.setdefault(what, []).append(f"{env_id} {VARIANTS.get(script, script)}")
    if not found:
        return None
    every = sum(len(runs_by_script) for runs_by_script in pools.values())
    clauses = [
        f"{'Every task and variant' if len(names) == every else ' / '.join(names)}: {what}."
        for what, names in found.items()
    ]
    return "Pooled runs that ran on different package versions or CPUs. " + " ".join(clauses)


def flag_differences(pools):
    """Per task, the flags whose values differ between its variants, among those that every
    variant's config.json has (the PER variants have flags of their own, such as alpha):
    {env_id: {flag: {script: value}}}, the tasks without differences left out."""
    found = {}
    for env_id, runs_by_script in pools.items():
        configs = {script: runs[0].flags for script, runs in runs_by_script.items()}
        shared = set.intersection(*(set(c) for c in configs.values()))
        differing = {
            flag: {script: config[flag] for script, config in configs.items()}
            for flag in sorted(shared)
            if len({json.dumps(config[flag]) for config in configs.values()}) > 1
        }
        if differing:
            found[env_id] = differing
    return found


def flag_warnings(pools):
    """One line per task whose variants ran with different flags: their comparison is not like
    for like."""
    return [
        f"{env_id}: the variants ran with different flags: "
        + "; ".join(
            f"{flag} " + ", ".join(f"{VARIANTS.get(s, s)}={v!r}" for s, v in values.items())
            for flag, values in differing.items()
        )
        for env_id, differing in flag_differences(pools).items()
    ]


def each_run_table(pools, records):
    """One row per run: the per-run numbers behind the IQMs, and where it first reached the
    task's threshold."""
    columns = ["task", "variant", "seed", "episodes in the run", "final return"]
    columns += ["best evaluation", "AUC"]
    columns += ["drop below best", "first at threshold (step, episode)"]
    columns += [heading for _, _, heading in RUN_MAXIMA]
    lines = ["| " + " | ".join(columns) + " |", "|---|---|" + "---:|" * (len(columns) - 2)]
    for env_id in pools:
        for script, runs in pools[env_id].items():
            for run, record in zip(runs, records[env_id][script]):
                if "reached" not in record:
                    first = "n/a"
                elif record["reached"]:
                    first = f"{record['steps']:,.0f}, {record['episodes']:,.0f}"
                else:
                    first = "never"
                cells = [env_id, VARIANTS.get(script, script), str(run.seed)]
                keys = ["trained", "final", "best", "auc", "drop"]
                cells += [f"{record[key]:,.0f}" for key in keys]
                peaks = [record[key] for key, _, _ in RUN_MAXIMA]
                peaks = [f"{peak:,.0f}" if np.isfinite(peak) else "n/a" for peak in peaks]
                lines.append("| " + " | ".join(cells + [first] + peaks) + " |")
    return "\n".join(lines)


def threshold_table():
    """THRESHOLDS as markdown."""
    lines = ["| task | threshold | why |", "|---|---:|---|"]
    lines += [f"| {env} | {value:,} | {why} |" for env, (value, why) in THRESHOLDS.items()]
    return "\n".join(lines)


def run_hours(run):
    """The run's wall-clock hours up to its last episode: the scripts log sps as the steps so far
    (global_step + 1) over the seconds since the start."""
    steps, sps = run.progress["global_step"][-1], run.progress["sps"][-1]
    return (steps + 1) / sps / 3600


def runs_used(pools, refused):
    """Which runs went into the numbers, what they cost, and which were refused and why."""
    lines = ["| task | variant | seeds | script_blob | hours |", "|---|---|---|---|---:|"]
    total = 0.0
    for env_id in pools:
        for script in pools[env_id]:
            runs = pools[env_id][script]
            seeds = ", ".join(str(r.seed) for r in runs)
            blobs = sorted({run.blob[:12] for run in runs if run.blob})
            blob = ", ".join(blobs) if blobs else "none (no provenance)"
            hours = sum(run_hours(run) for run in runs)
            total += hours
            cells = [env_id, VARIANTS.get(script, script), seeds, blob, f"{hours:.2f}"]
            lines.append("| " + " | ".join(cells) + " |")
    runs = sum(len(runs) for scripts in pools.values() for runs in scripts.values())
    lines += ["", f"{runs} runs, {total:.2f} core-hours in all (one core a run, wall clock)."]
    machines = machine_differences(pools)
    if machines:
        lines += ["", machines]
    if refused:
        lines += ["", "Refused:", ""]
        lines += [f"- `{os.path.basename(path)}`: {reason}" for path, reason in refused]
    return "\n".join(lines)


def results_markdown(pools, refused, command, reps, seed, min_seeds=MIN_SEEDS):
    """The whole of results.md."""
    records = records_by_task(pools)
    tasks = [task_table(e, pools[e], records[e], reps, seed) for e in pools]
    warnings = [f"**Not like for like.** {line}" for line in flag_warnings(pools)]
    warnings += [f"**No provenance.** {line}." for line in unprovenanced_warnings(pools)]
    return "\n\n".join(
        [
            "# Results",
            *warnings,
            f"Made by `{command}`. Each cell: the interquartile mean (IQM) across seeds, then its "
            f"95% percentile bootstrap confidence interval (nominal; under-covers at 5 seeds), "
            f"stratified ({reps} resamples of the seeds). Final "
            f"return: mean of a run's last {FINAL_EVALS} evaluations. AUC: its mean evaluation "
            "return over the run. Drop below best: the mean over its evaluations of how far each "
            "lies below the best before it (lower is steadier). Steps and episodes to threshold: "
            "the first evaluation at or above the task's threshold; a run that never gets there "
            "counts as its whole budget (all its steps, all its episodes), so where not every run "
            "reached it, the figure is a lower bound.",
            *tasks,
            "## Probability that PER beats uniform",
            "P(X > Y): the chance that a run of the PER variant scores higher than a run of "
            "uniform (Mann-Whitney U / (n m), ties count one half; 0.5 = no difference), with its "
            "95% bootstrap CI (seeds resampled per variant and per task). 'all tasks' averages "
            f"the tasks, each counting the same, over the tasks where both variants have at "
            f"least {min_seeds} seeds (`--min-seeds`); the seeds column counts the runs behind "
            "each row.",
            improvement_table(records, reps, seed, min_seeds),
            "## The paper's measures",
            "Max average return: the largest, over the evaluations, of the return averaged "
            "(mean) across seeds, as in the paper's Table 1; where it was, in environment steps "
            "and in training episodes (the seeds' mean). Episodes in the run: how many training "
            "episodes each run finished in its budget (IQM [95% CI]). Episodes to threshold, / "
            "uniform's: the IQM of the PER variant's episodes to the task's threshold divided by "
            "uniform's, with its 95% bootstrap CI (the paper's claim 1 is about 0.5). A run that "
            "never reaches the threshold counts as all its episodes, fewer than it needed: where "
            "only PER's runs include such runs the ratio is a lower bound (≥, no CI), where only "
            "uniform's do, an upper bound (≤); where both do, or fewer than half of either "
            "side's runs reached the threshold, it is the budget, not a result (n/a).",
            paper_measures_table(pools, records, reps, seed),
            "## The paper's numbers",
            "What the paper reports, for scale: beside uniform replay its DDPG's numbers, beside "
            "either PER variant its PER-DDPG's (the paper's PER is rank-based). Max average "
            "return, at episode: its Table 1, the largest average return over training and the "
            "training episode it came at. Runs that trained that long: how many of these runs "
            "finished at least that many training episodes (episodes in the run), so that the "
            "max average return above spans as many episodes as the paper's. Average return: "
            "what its Sec. 3.2 says PER reaches on Hopper and Walker2d.",
            paper_numbers_table(pools, records),
            "## Reaching the threshold",
            "The fraction of runs whose evaluation return had reached the task's threshold, by a "
            "quarter, half, three quarters and all of the budget (in each task's heading above), "
            "with its 95% percentile bootstrap CI (nominal). All runs of a task have the same "
            "budget, so a run that never reaches the threshold is censored at its end, and this "
            "fraction is the Kaplan-Meier estimate of reaching it by then: unlike the episodes to "
            "the threshold, it needs no value for the runs that never got there. "
            "`threshold_reached.png` draws it at every evaluation.",
            reached_table(pools, records, reps, seed),
            "## What each variant replayed",
            "Per run, the mean over the episodes of the second half of training of each episode's "
            "mean over its updates; then IQM across seeds [95% CI]. Age: environment steps since "
            "a replayed transition was stored. ESS: effective sample size (sum w)^2 / sum w^2 of "
            "a batch's importance weights (the batch size when all weights are equal). Max "
            "priority: the largest replayed |TD error| of the run (proportional: plus eps), its "
            "running maximum at the end; every new transition enters with it (proportional: "
            "raised to alpha). Largest |Q|: the largest magnitude, over the run's episodes, of "
            "the critic's mean Q on the batches it replayed in the episode. No true value "
            "exceeds the largest one-step reward over 1 - gamma (100 rewards at gamma 0.99); a "
            "critic whose values run away passes it by orders of magnitude. Largest critic "
            "loss: the same maximum of the episode's mean critic loss, the squared TD error "
            "(PER: weighted by the importance weights, which are at most 1, so at most the "
            "unweighted one); a critic can fail with bounded values, its loss growing instead.",
            diagnostics_table(records, reps, seed),
            "## Each run",
            "The numbers of each run that the IQMs above summarize, and its best evaluation (the "
            "largest mean over one evaluation's episodes). Episodes in the run: the training "
            "episodes it finished in its budget. First at threshold: the step and the "
            "training episode of its first evaluation at or above the task's threshold. Largest "
            "|Q| and largest critic loss: as in the replay table above.",
            each_run_table(pools, records),
            "## Thresholds",
            threshold_table(),
            "## Runs",
            "Hours: the wall-clock time of the runs, one torch thread each, summed over the "
            "seeds; a run's is its steps over the steps per second it logged (progress.csv's "
            "`sps`), so it counts evaluations and includes any slowdown from sharing the "
            "machine.",
            runs_used(pools, refused),
        ]
    )


def parse_args(argv):
    """The command line; bad input fails with one line."""
    parser = cli.report_parser(__doc__.splitlines()[0], "results.md and the figures")
    parser.add_argument(
        "--diagnostics-env", help="task of replay_diagnostics.png (default: the first that logs it)"
    )
    parser.add_argument(
        "--min-seeds",
        type=int,
        default=MIN_SEEDS,
        help="fewest seeds of each variant for a task to count in the 'all tasks' rows",
    )
    cli.add_env_ids(parser)
    args = parser.parse_args(argv)
    cli.check_report(args)
    if args.min_seeds < 1:
        cli.fail(f"--min-seeds must be at least 1, got {args.min_seeds}")
    return args


def read_pools(folders, env_ids=None):
    """The pooled runs of the tasks `env_ids` (None: all), in table order, and the refused runs;
    both named on stderr, with the warnings."""
    runs, refused = cli.usable(folders)
    pools, left_out = pools_by_task(cli.of_env_ids(runs, env_ids))
    cli.skip_lines(left_out)
    for line in flag_warnings(pools) + unprovenanced_warnings(pools):
        print(f"warning: {line}", file=sys.stderr)
    return pools, refused + left_out


def write_figures(pools, out, diagnostics_env, reps, seed):
    """learning_curves.png, threshold_reached.png and replay_diagnostics.png, where there is
    something to draw."""
    thresholds = {env: value for env, (value, _) in THRESHOLDS.items()}
    curves = os.path.join(out, "learning_curves.png")
    figures.learning_curves(pools, thresholds, VARIANTS, curves, reps, seed)
    reached = reach_curves(pools, records_by_task(pools))
    if reached:
        path = os.path.join(out, "threshold_reached.png")
        figures.threshold_reached(reached, VARIANTS, path, reps, seed)
    else:
        print("no task has a threshold: no threshold_reached.png", file=sys.stderr)
    if diagnostics_env is None:
        print("no run logs the replay diagnostics: no replay_diagnostics.png", file=sys.stderr)
        return
    diagnostics = os.path.join(out, "replay_diagnostics.png")
    figures.replay_diagnostics(
        pools[diagnostics_env], diagnostics_env, VARIANTS, diagnostics, reps, seed
    )


def main(argv):
    """Read, pool, and write the table and the figures."""
    args = parse_args(argv)
    pools, refused = read_pools(args.folders, args.env_ids)
    diagnostics_env = args.diagnostics_env or figures.first_with_diagnostics(pools)
    if args.diagnostics_env and args.diagnostics_env not in pools:
        cli.fail(
            f"--diagnostics-env {args.diagnostics_env}: no usable runs (tasks: {', '.join(pools)})"
        )
    cli.make_out(args.out)
    command = cli.command_line("analyze", argv)
    text = results_markdown(pools, refused, command, args.reps, args.seed, args.min_seeds)
    cli.write_text(os.path.join(args.out, "results.md"), text + "\n")
    write_figures(pools, args.out, diagnostics_env, args.reps, args.seed)
