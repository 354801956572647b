"""How often each comparison the analysis prints would show its effect on another set of seeds.

    python -m plots preset-power sweep/paper --steps 25000 50000 --out results/preset_power

A preset that promises a result should show it on the machine that runs it, where the seeds give
other curves than ours (another CPU rounds differently). This tool asks, of the committed runs,
how often each comparison that plots/analyze.py prints for a task would show its effect, as
analyze.py prints it, had the runs been another set of seeds:

- P(PER > uniform) on the final return and on the AUC, and P(PER steadier) on the drop below best
  (analyze.py's improvement table): shown when its 95% CI excludes 0.5;
- PER's episodes to the threshold over uniform's (the paper's measure, analyze.py's paper table):
  shown when its 95% CI excludes 1; where analyze.py prints a bound or "n/a" (runs that never
  reached the threshold), not shown.

"Shown" counts only an interval on the side of the estimate from all the runs: a preset that shows
the opposite has not shown its result. For each task, PER variant and budget it writes the
estimate from all n seeds the two variants share, then the fraction of seed sets in which the
comparison is shown:

- every subset of k of the n seeds, for k from 5 to n - 1: how the result holds as seeds are left
  out. These subsets overlap (two of 8 of 10 share at least 6 seeds), so they are not independent
  samples of new seeds, and at k = n there is one subset, the runs themselves;
- `--draws` sets of k seeds drawn with replacement from the n, for k from 5 to n: the bootstrap's
  stand-in for k new seeds, the n runs standing for the population of runs. This is the number a
  preset of k seeds should be chosen by: the fraction of new k-seed sweeps that would show the
  result, were the runs' spread the true one.

A seed set takes both variants' runs of the same seeds, as a preset runs them. `--steps` cuts the
runs at a number of steps (the evaluations up to it, the episodes ended by it), as if they had been
that long: exact for uniform, only near for PER, whose beta anneals to 1 over its whole budget.
Each interval is the one analyze.py prints (`--reps` resamples, seed `--seed`).

Writes --out/preset_power.md and prints it. Bad input prints one line on stderr, exits with code 2
and writes nothing.
"""

import dataclasses
import itertools
import os

import numpy as np

from plots import cli
from plots.estimators import average_probability_of_improvement
from plots.measures import (
    BASELINE,
    THRESHOLDS,
    VARIANTS,
    estimate,
    iqm_ratio,
    pools_by_task,
    run_record,
)

SMALLEST = 5  # the fewest seeds of a seed set: the paper grid's locomotion tasks have 5
# (key, what analyze.py prints, the value of no effect, sign making "higher is better")
MEASURES = [
    ("final", "P(PER > uniform), final return", 0.5, 1),
    ("auc", "P(PER > uniform), AUC", 0.5, 1),
    ("drop", "P(PER steadier), drop below best", 0.5, -1),
    ("episodes", "episodes to threshold, PER / uniform", 1.0, 1),
]


def cut(run, steps):
    """The run as if it had ended at `steps`: its evaluations up to it, its episodes ended by it."""
    evals = {k: v[run.evals["global_step"] <= steps] for k, v in run.evals.items()}
    progress = {k: v[run.progress["global_step"] <= steps] for k, v in run.progress.items()}
    config = {**run.config, "total_timesteps": steps}
    return dataclasses.replace(run, evals=evals, progress=progress, config=config)


def records(runs, steps):
    """{seed: analyze.run_record} of the runs cut at `steps`."""
    threshold = THRESHOLDS.get(runs[0].env_id, (None,))[0]
    return {run.seed: run_record(cut(run, steps), threshold) for run in runs}


def interval(measure, per, uniform, reps, seed):
    """(point, low, high) of one measure on two lists of run records, as analyze.py computes it,
    or None where analyze.py prints no interval (episodes: a bound or n/a, as
    analyze.episode_ratio_cell decides)."""
    key, _, _, sign = next(m for m in MEASURES if m[0] == measure)
    if key == "episodes":
        for rows in (per, uniform):
            reached = sum(r["reached"] for r in rows)
            if reached < len(rows):  # a bound on one side, n/a on both or below half
                return None
        values = [[np.array([r["episodes"] for r in rows])] for rows in (per, uniform)]
        return estimate(iqm_ratio, *values, reps=reps, seed=seed)
    values = [[sign * np.array([r[key] for r in rows])] for rows in (per, uniform)]
    return estimate(average_probability_of_improvement, *values, reps=reps, seed=seed)


def shown(found, null, side):
    """Whether an interval shows the effect: it excludes `null` on `side` (+1 above, -1 below)."""
    if found is None or np.isnan(found[1]):
        return False
    point, low, high = found
    return low > null if side > 0 else high < null


def seed_sets(seeds, k, draws, rng):
    """(every subset of k of the seeds, `draws` sets of k drawn with replacement)."""
    subsets = list(itertools.combinations(seeds, k)) if k < len(seeds) else []
    drawn = [tuple(rng.choice(seeds, size=k, replace=True)) for _ in range(draws)]
    return subsets, drawn


def fraction_shown(measure, per, uniform, sets, null, side, reps, seed):
    """The fraction of seed sets in which the measure is shown on `side`, or None without sets."""
    if not sets:
        return None
    hits = [
        shown(
            interval(measure, [per[s] for s in set_], [uniform[s] for s in set_], reps, seed),
            null,
            side,
        )
        for set_ in sets
    ]
    return float(np.mean(hits))


def power_rows(pools, steps_list, draws, reps, seed):
    """One row per task, budget, PER variant and measure: (cells, {(kind, k): fraction})."""
    rows = []
    for env_id, by_script in pools.items():
        if BASELINE not in by_script:
            continue
        budget = by_script[BASELINE][0].config["total_timesteps"]
        for steps in [s for s in steps_list or [budget] if s <= budget]:  # no cut past the end
            uniform = records(by_script[BASELINE], steps)
            for script in [s for s in by_script if s != BASELINE]:
                per = records(by_script[script], steps)
                seeds = sorted(set(per) & set(uniform))
                if len(seeds) < SMALLEST:
                    continue
                rng = np.random.default_rng(seed)
                sets = {k: seed_sets(seeds, k, draws, rng) for k in range(SMALLEST, len(seeds) + 1)}
                for key, name, null, _ in MEASURES:
                    if key == "episodes" and env_id not in THRESHOLDS:
                        continue
                    full = interval(
                        key, [per[s] for s in seeds], [uniform[s] for s in seeds], reps, seed
                    )
                    side = 1 if full is not None and full[0] > null else -1
                    fractions = {}
                    for k, (subsets, drawn) in sets.items():
                        for kind, chosen in (("subsets", subsets), ("draws", drawn)):
                            fractions[kind, k] = fraction_shown(
                                key, per, uniform, chosen, null, side, reps, seed
                            )
                    cells = [env_id, f"{steps:,}", VARIANTS.get(script, script), name]
                    cells.append(full_cell(full, len(seeds), null))
                    rows.append((cells, fractions))
    return rows


def full_cell(found, n, null):
    """The estimate from all n seeds, as analyze.py prints it."""
    if found is None:
        return f"{n} seeds: no interval (runs that never reached the threshold)"
    point, low, high = found
    return f"{n} seeds: {point:.2f} [{low:.2f}, {high:.2f}]" + " (shown)" * shown(
        found, null, 1 if point > null else -1
    )


def percent(value):
    """'84%', or '-' where there is no such seed set."""
    return "-" if value is None else f"{value:.0%}"


def table(rows):
    """The markdown table of power_rows."""
    sizes = sorted({k for _, fractions in rows for _, k in fractions})
    columns = ["task", "steps", "PER variant", "measure", "all seeds [95% CI]"]
    columns += [f"subsets of {k}" for k in sizes[:-1]]
    columns += [f"draws of {k}" for k in sizes]
    lines = [
        "| " + " | ".join(columns) + " |",
        "|---|---:|---|---|---" + "|---:" * (2 * len(sizes) - 1) + "|",
    ]
    for cells, fractions in rows:
        cells = cells + [percent(fractions.get(("subsets", k))) for k in sizes[:-1]]
        cells += [percent(fractions.get(("draws", k))) for k in sizes]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(rows, command, draws, reps, seed):
    """The whole of preset_power.md."""
    return "\n\n".join(
        [
            "# How often each comparison would show its effect on another set of seeds",
            f"Made by `{command}`. All seeds: the estimate and 95% CI analyze.py prints from all "
            "the seeds both variants ran ((shown): the CI excludes no effect, 0.5 for a "
            "probability, 1 for the ratio of episodes). Subsets of k: the fraction of all "
            "subsets of k of those seeds whose CI excludes no effect on the side of the "
            "estimate from all seeds (the subsets overlap: not independent samples of new "
            f"seeds). Draws of k: the same fraction over {draws} sets of k seeds drawn with "
            "replacement (the bootstrap's stand-in for k new seeds). Both variants' runs of the "
            "same seeds go together. Every CI as analyze.py computes it "
            f"({reps} resamples, seed {seed}); the episodes to the threshold count as not shown "
            "where analyze.py prints a bound or n/a. A budget below the runs' own cuts them "
            "there: exact for uniform, only near for PER (beta anneals over the whole budget).",
            table(rows),
        ]
    )


def parse_args(argv):
    """The command line; bad input fails with one line."""
    parser = cli.report_parser(__doc__.splitlines()[0], "preset_power.md")
    parser.add_argument(
        "--steps", type=int, nargs="+", help="budgets to cut the runs at (default: the runs' own)"
    )
    cli.add_env_ids(parser)
    parser.add_argument("--draws", type=int, default=1000, help="seed sets drawn per size")
    args = parser.parse_args(argv)
    cli.check_report(args)
    if args.draws < 1:
        cli.fail(f"--draws must be at least 1, got {args.draws}")
    if args.steps and min(args.steps) < 1:
        cli.fail(f"--steps must be at least 1, got {min(args.steps)}")
    return args


def main(argv):
    """Read and pool the runs; write and print the table."""
    args = parse_args(argv)
    runs, _ = cli.usable(args.folders)
    pools, left_out = pools_by_task(cli.of_env_ids(runs, args.env_ids))
    cli.skip_lines(left_out)
    # in the order --env-ids gives them
    pools = {env_id: pools[env_id] for env_id in args.env_ids or pools if env_id in pools}
    rows = power_rows(pools, args.steps, args.draws, args.reps, args.seed)
    if not rows:
        cli.fail(f"no task has uniform and a PER variant with {SMALLEST}+ shared seeds")
    command = cli.command_line("preset-power", argv)
    text = markdown(rows, command, args.draws, args.reps, args.seed) + "\n"
    print(text, end="")
    cli.make_out(args.out)
    cli.write_text(os.path.join(args.out, "preset_power.md"), text)
