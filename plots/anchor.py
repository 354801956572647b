"""Our runs against an outside anchor: Tianshou's DDPG benchmark on the same three locomotion tasks.

    python -m plots anchor sweep/paper --out results/paper

Writes into --out:

- anchor.md: per task, at 100k, 200k and 300k environment steps, the IQM of our runs and of
  Tianshou's 10 seeds, each with its 95% stratified bootstrap CI, and P(ours > Tianshou), the
  chance that one of our runs scores higher than one of theirs, with its CI; then that
  probability averaged over the tasks;
- anchor.png: per task, both evaluation curves against environment steps (IQM across seeds,
  shaded: 95% bootstrap CI);
- critic_loss.png: per task, one point per run, its evaluation return at the last of --steps
  against the largest mean critic loss of an episode by then (log scale): a run whose critic
  diverged lies far to the right.

The anchor's curves, where they come from and how its setup differs from ours are in
plots/anchor/ (README.md there). Its `env_step` leaves out the 25,000 uniformly random steps
Tianshou collects before training, so a row `env_step = x` is at x + 25,000 environment steps
(ANCHOR_WARMUP); our `global_step` counts every step. Both sides evaluate every 5,000 steps, so
the curves are compared only at the steps where both have an evaluation, with no interpolation;
a step one side lacks is named as missing.

Runs are found and pooled by run_folders.pool_runs, which uses finished runs only. With
--include-running, runs that have not reached their total_timesteps yet (the sweep's `_running/`
included) are used up to the step each has reached, and every number says how many runs it has.

With --base FOLDER, every setting is its own pool (the runs of one script with the same flags),
named by the flags where it differs from the runs below FOLDER, and anchor.md gains a table per
task of each setting against that base (its own script's runs there): P(setting > base), and the
largest mean critic loss of an episode so far (a critic that diverges shows there first). This is
how the study of what separates the field runs from Tianshou's is read, one change at a time:

    python -m plots anchor sweep/field sweep/field_probes sweep/cause --base sweep/field \\
        --steps 50000 75000 100000 --out results/cause

Bad input prints one line on stderr and exits with code 2.
"""

import dataclasses
import json
import os
from collections import defaultdict

import matplotlib.pyplot as plt
import numpy as np

from plots import cli, figures
from plots.estimators import (
    average_probability_of_improvement,
    pooled_iqm,
    stratified_bootstrap_ci,
)
from plots.measures import VARIANTS, cell
from plots.provenance import ROOT
from plots.run_folders import (
    flag_option,
    pool_by,
    pool_runs,
    read_columns,
    refusal,
    usable_runs,
)

ANCHOR_DIR = str(ROOT / "data" / "anchor")
# Our task -> the anchor's task (gym's v3 MuJoCo tasks; data/anchor/README.md on how they differ).
ANCHOR_TASKS = {
    "Hopper-v5": "Hopper-v3",
    "Walker2d-v5": "Walker2d-v3",
    "HalfCheetah-v5": "HalfCheetah-v3",
}
ANCHOR_WARMUP = 25_000  # random steps before Tianshou's trainer starts counting env_step
CHECK_STEPS = (100_000, 200_000, 300_000)
ANCHOR_LABEL = "Tianshou DDPG"
ANCHOR_COLOR = "black"


class AnchorError(Exception):
    """An anchor file that cannot be read: the message says why."""


@dataclasses.dataclass
class Anchor:
    """One task's anchor curves: `returns` has one row per seed, one column per evaluation at
    `steps` environment steps (the warm-up included)."""

    env_id: str
    steps: np.ndarray
    returns: np.ndarray
    seeds: list


def anchor_path(anchor_env_id):
    """The committed CSV of one of the anchor's tasks."""
    return os.path.join(ANCHOR_DIR, f"tianshou_ddpg_{anchor_env_id}.csv")


def load_anchor(anchor_env_id, path=None):
    """Read Tianshou's merged CSV: `env_step`, the mean and std over seeds (`rew`, `rew:shaded`,
    not used here: they are recomputed from the seeds), then one `rew:seed_...` column per seed."""
    path = path or anchor_path(anchor_env_id)
    try:
        columns = read_columns(path)
    except (OSError, ValueError) as error:
        raise AnchorError(f"{path}: unreadable ({type(error).__name__}: {error})") from None
    seeds = [name for name in columns if name.startswith("rew:seed_")]
    if "env_step" not in columns or not seeds:
        raise AnchorError(f"{path}: needs the columns env_step and rew:seed_...")
    returns = np.stack([columns[name] for name in seeds])
    if np.isnan(returns).any() or np.isnan(columns["env_step"]).any():
        raise AnchorError(f"{path}: has empty cells")
    steps = columns["env_step"] + ANCHOR_WARMUP
    return Anchor(anchor_env_id, steps, returns, [name[len("rew:") :] for name in seeds])


def refusal_so_far(run):
    """run_folders.refusal for a run judged as if it had been meant to stop where it is: every
    check but completeness."""
    if len(run.evals["global_step"]) == 0:
        return "eval.csv is empty"
    reason = refusal(run)
    return None if reason and reason.startswith("incomplete:") else reason


def with_running(folders):
    """The folders and the sweep's `_running/` folders below them."""
    roots = list(folders)
    for folder in folders:
        for root, dirs, _ in os.walk(folder):
            roots += [os.path.join(root, name) for name in dirs if name == "_running"]
    return roots


def variant_pools(pools):
    """{env_id: {variant name: runs}} from pool_runs' {env_id: {script: runs}}."""
    return {
        env_id: {VARIANTS.get(script, script): runs for script, runs in by_script.items()}
        for env_id, by_script in pools.items()
    }


def base_label(label):
    """The label of the base of a setting's variant: labels read "variant: how it differs"."""
    return f"{label.split(': ', 1)[0]}: base"


def setting_label(run, base):
    """The run's variant and the flags where it differs from the base run, as options; the
    length of its runs where that differs (runs are compared at equal steps)."""
    variant = VARIANTS.get(run.script, run.script)
    if base is None:
        return f"{variant}: no base run"
    keys = sorted(
        key
        for key in set(run.flags) | set(base.flags)
        if key != "total_timesteps" and run.flags.get(key) != base.flags.get(key)
    )
    options = " ".join(flag_option(key, run.flags.get(key)) for key in keys)
    label = f"{variant}: {options or 'base'}"
    total = run.flags.get("total_timesteps")
    if total != base.flags.get("total_timesteps"):
        label += f" ({total:,}-step runs)"
    return label


def pool_by_setting(folders, base_folder, equivalences, judge=refusal):
    """Every setting its own pool: ({env_id: {label: runs}}, refused). A setting is the runs of
    one script with the same flags (each pooled by run_folders.choose_group, so their code must
    agree too); its label says how it differs from the runs of its script below base_folder. The
    base comes first, then the settings in the order their first runs started."""
    runs, refused = usable_runs(folders, equivalences, judge)
    inside = os.path.abspath(base_folder) + os.sep
    in_base = [run for run in runs if os.path.abspath(run.path).startswith(inside)]
    bases, _ = pool_by(in_base, lambda run: (run.env_id, run.script))
    settings, setting_refusals = pool_by(
        runs, lambda run: (run.env_id, run.script, json.dumps(run.flags, sort_keys=True))
    )
    pools = defaultdict(dict)
    for (env_id, script, _), kept in sorted(
        settings.items(), key=lambda item: min(run.unix_time for run in item[1])
    ):
        base = bases.get((env_id, script), [None])[0]
        pools[env_id][setting_label(kept[0], base)] = kept
    for env_id, by_label in pools.items():  # the base first
        pools[env_id] = dict(
            sorted(by_label.items(), key=lambda item: item[0] != base_label(item[0]))
        )
    return dict(pools), refused + setting_refusals


def return_at(run, step):
    """The run's evaluation return at `step` exactly; NaN where it has no evaluation there."""
    hits = np.flatnonzero(run.evals["global_step"] == step)
    return run.evals["eval_return_mean"][hits[0]] if len(hits) else np.nan


def returns_at(runs, step):
    """The evaluation return of each run that has an evaluation at `step` exactly."""
    found = np.array([return_at(run, step) for run in runs])
    return found[np.isfinite(found)]


def interval(scores_list, reps, seed, statistic=pooled_iqm):
    """(point, low, high) of `statistic` over per-task score arrays, 95% stratified bootstrap."""
    point, low, high = stratified_bootstrap_ci(statistic, *scores_list, reps=reps, seed=seed)
    return float(point), float(low), float(high)


def compare_task(anchor, runs, steps=CHECK_STEPS, reps=2000, seed=0):
    """One row per step: {step, n_ours, n_theirs, ours, theirs, p} with (point, low, high)
    triples, or {step, missing: why} where one side has no evaluation at that step."""
    rows = []
    reached = max(run.evals["global_step"][-1] for run in runs)
    for step in steps:
        ours = returns_at(runs, step)
        hits = np.flatnonzero(anchor.steps == step)
        if len(ours) == 0:
            why = f"not reached (our runs reach {int(reached):,})" if step > reached else ""
            rows.append({"step": step, "missing": why or "no evaluation of ours at this step"})
            continue
        if len(hits) == 0:
            rows.append({"step": step, "missing": "no evaluation of the anchor at this step"})
            continue
        theirs = anchor.returns[:, hits[0]]
        rows.append(
            {
                "step": step,
                "n_ours": len(ours),
                "n_theirs": len(theirs),
                "ours": interval([[ours]], reps, seed),
                "theirs": interval([[theirs]], reps, seed),
                "p": interval([[ours], [theirs]], reps, seed, average_probability_of_improvement),
                "scores": (ours, theirs),
            }
        )
    return rows


def anchored_pools(pools):
    """Our tasks that have an anchor, in ANCHOR_TASKS' order."""
    return {env_id: pools[env_id] for env_id in ANCHOR_TASKS if env_id in pools}


def critic_loss_by(run, step):
    """The largest mean critic loss of an episode of the run that ended by `step`; NaN for a run
    with no update by then, or whose progress.csv has no qf_loss."""
    steps = run.progress["global_step"]
    losses = run.progress.get("qf_loss", np.full(len(steps), np.nan))[steps <= step]
    return np.nanmax(losses) if np.isfinite(losses).any() else np.nan


def largest_critic_loss(runs, step):
    """The median over runs of critic_loss_by (NaN where a run has none)."""
    return float(np.median([critic_loss_by(run, step) for run in runs]))


def loss_cell(loss):
    """A critic loss for the table: n/a where a run had none."""
    return f"{loss:,.1f}" if np.isfinite(loss) else "n/a"


def base_tables(pools, steps, reps, seed):
    """With a base: per task, each setting against the base at each step."""
    lines = [
        "",
        "## Each setting against the base",
        "",
        "P(setting > base): the chance that a run of the setting scores higher than a run of the "
        "base of its own variant at that step, ties counting one half. Largest critic loss: the "
        "largest mean critic loss of an episode that ended by that step, the median over the runs.",
    ]
    for env_id, by_label in pools.items():
        lines += ["", f"### {env_id}", ""]
        lines += [
            "| steps | setting | runs | IQM [95% CI] | P(setting > base) [95% CI] "
            "| largest critic loss |",
            "|---|---|---|---|---|---|",
        ]
        for step in steps:
            bases = {
                label: returns_at(runs, step)
                for label, runs in by_label.items()
                if label == base_label(label)
            }
            for label, runs in by_label.items():  # each setting against its own variant's base
                base_scores = bases.get(base_label(label), np.array([]))
                scores = returns_at(runs, step)
                if len(scores) == 0:
                    continue
                p = "n/a"
                if len(base_scores) and label != base_label(label):
                    p = cell(
                        interval(
                            [[scores], [base_scores]],
                            reps,
                            seed,
                            average_probability_of_improvement,
                        ),
                        2,
                    )
                lines.append(
                    f"| {step:,} | {label} | {len(scores)} | "
                    f"{cell(interval([[scores]], reps, seed), 1)} | {p} "
                    f"| {loss_cell(largest_critic_loss(runs, step))} |"
                )
    return lines


def markdown(pools, anchors, command, reps, seed, steps=CHECK_STEPS, out=".", base=None):
    """anchor.md, to be written into the folder out: the per-task tables, then P(ours >
    Tianshou) averaged over the tasks; with base (the folder of the base runs), each setting
    against the base. `pools`: {env_id: {variant or setting: runs}}."""
    readme = os.path.relpath(os.path.join(ANCHOR_DIR, "README.md"), os.path.abspath(out))
    lines = [
        "# Our DDPG against Tianshou's DDPG benchmark",
        "",
        f"Made by `{command}`. The anchor is Tianshou's DDPG on gym's v3 tasks, 10 seeds, "
        "a noise-free test of 10 episodes every 5,000 steps; its data, source, licence and "
        "how its setup differs from ours (hyperparameters, v3 against v5 tasks) are in "
        f"[data/anchor/README.md]({readme}). It is an outside check of scale, not a "
        "like-for-like rerun.",
        "",
        f"Steps are environment steps; the anchor's `env_step` is shifted by its "
        f"{ANCHOR_WARMUP:,} random warm-up steps. Both sides are compared only at steps where "
        "both have an evaluation (no interpolation). IQM: the mean of the middle 50% of the "
        "runs' evaluation returns; P(ours > Tianshou): the chance that one of our runs scores "
        "higher than one of Tianshou's, ties counting one half. Brackets: 95% stratified "
        f"bootstrap confidence intervals ({reps} resamples, seed {seed}).",
    ]
    if base:
        lines += [
            "",
            f"Each setting is pooled on its own and named by the flags where it differs from the "
            f"runs below `{base}` (the base). Runs of different lengths are compared at equal "
            "steps: the uniform script has no schedule tied to a run's length, the PER scripts "
            "anneal β over it.",
        ]
    by_script_step = defaultdict(dict)  # (variant, step) -> {env_id: (ours, theirs)}
    for env_id, runs_by_script in pools.items():
        anchor = anchors[env_id]
        lines += ["", f"## {env_id} (anchor: {anchor.env_id})", ""]
        lines += [
            "| steps | variant | our runs | ours: IQM [95% CI] | Tianshou: IQM [95% CI] "
            "| P(ours > Tianshou) [95% CI] |",
            "|---|---|---|---|---|---|",
        ]
        missing = []
        for label, runs in runs_by_script.items():
            for row in compare_task(anchor, runs, steps, reps, seed):
                if "missing" in row:
                    missing.append(f"- {row['step']:,} steps, {label}: {row['missing']}.")
                    continue
                by_script_step[label, row["step"]][env_id] = row["scores"]
                lines.append(
                    f"| {row['step']:,} | {label} | {row['n_ours']} | {cell(row['ours'], 1)} "
                    f"| {cell(row['theirs'], 1)} ({row['n_theirs']} seeds) "
                    f"| {cell(row['p'], 2)} |"
                )
        if missing:
            lines += ["", "Missing:", "", *missing]
    lines += [
        "",
        "## P(ours > Tianshou), averaged over the tasks",
        "",
        "Each task counts the same; the bootstrap resamples every task's runs on its own. Only "
        f"where all of {', '.join(pools)} have the step.",
        "",
        "| steps | variant | P(ours > Tianshou) [95% CI] |",
        "|---|---|---|",
    ]
    for (label, step), tasks in sorted(by_script_step.items(), key=lambda item: item[0][1]):
        if len(tasks) == len(pools):
            ours = [scores[0] for scores in tasks.values()]
            theirs = [scores[1] for scores in tasks.values()]
            p = interval([ours, theirs], reps, seed, average_probability_of_improvement)
            lines.append(f"| {step:,} | {label} | {cell(p, 2)} |")
    if base:
        lines += base_tables(pools, steps, reps, seed)
    return "\n".join(lines)


def pool_labels(pools):
    """Every variant or setting of the pools in one order, which gives each its color."""
    labels = list(VARIANTS.values())
    for by_label in pools.values():
        labels += [label for label in by_label if label not in labels]
    return labels


def figure(pools, anchors, path, reps, seed, up_to=None):
    """anchor.png: per task, our variants' curves and the anchor's over the same steps, side by
    side; with up_to (a base's settings, whose names are long), one task per row up to that step,
    each setting in the same color in every row, the legend beside the panel."""
    labels = pool_labels(pools)
    rows, columns = (len(pools), 1) if up_to else (1, len(pools))
    size = (13, 3.6 * len(pools)) if up_to else (5 * len(pools), 4)
    fig, axes = plt.subplots(rows, columns, figsize=size, squeeze=False)
    for ax, (env_id, runs_by_script) in zip(axes.flat, pools.items()):
        last = 0
        for label, runs in runs_by_script.items():
            steps, returns = figures.step_curves(runs)
            shown = steps <= (up_to or steps[-1])
            line_color = figures.color(label, labels)
            figures.draw(ax, steps[shown], returns[:, shown], label, line_color, reps, seed)
            last = max(last, steps[shown][-1])
        anchor = anchors[env_id]
        shown = anchor.steps <= last
        if shown.any():
            label = f"{ANCHOR_LABEL}, {anchor.env_id}"
            returns = anchor.returns[:, shown]
            figures.draw(ax, anchor.steps[shown], returns, label, ANCHOR_COLOR, reps, seed)
        ax.set(title=env_id, xlabel="environment steps", ylabel="evaluation return")
        if up_to:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        else:
            ax.legend(fontsize=8)
    fig.suptitle("Ours against Tianshou's DDPG: IQM across seeds, shaded: 95% bootstrap CI")
    fig.tight_layout()
    figures.save(fig, path)


def critic_figure(pools, path, step):
    """critic_loss.png: per task, one point per run, its evaluation return at `step` against the
    largest mean critic loss of an episode by then (log scale), each setting in its anchor.png
    color. A run whose critic diverged lies far to the right."""
    labels = pool_labels(pools)
    fig, axes = plt.subplots(1, len(pools), figsize=(5 * len(pools), 5), squeeze=False)
    handles = {}
    for ax, (env_id, by_label) in zip(axes.flat, pools.items()):
        drawn = False
        for label, runs in by_label.items():
            points = np.array([(critic_loss_by(run, step), return_at(run, step)) for run in runs])
            points = points[np.isfinite(points).all(axis=1)]
            if len(points):
                line_color = figures.color(label, labels)
                handles[label] = ax.scatter(*points.T, color=line_color, s=24, label=label)
                drawn = True
        if not drawn:
            message = f"no run has both an evaluation\nand a critic loss by {step:,} steps"
            ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes)
        ax.set(title=env_id, xscale="log" if drawn else "linear")
        ax.set_ylabel(f"evaluation return at {step:,} steps")
        ax.set_xlabel(f"largest mean critic loss of an episode by {step:,} steps")
    if handles:
        fig.legend(handles.values(), handles.keys(), loc="lower center", fontsize=7, ncol=2)
    fig.suptitle("Each run's return against its critic's largest loss")
    legend_rows = (len(handles) + 1) // 2
    fig.tight_layout(rect=(0, 0.04 + 0.032 * legend_rows, 1, 1))  # room for the legend below
    figures.save(fig, path)


def parse_args(argv):
    """The command line; bad input fails with one line."""
    parser = cli.report_parser(__doc__.splitlines()[0], "anchor.md, anchor.png and critic_loss.png")
    parser.add_argument(
        "--include-running",
        action="store_true",
        help="also use runs short of their total_timesteps, up to the step each has reached",
    )
    parser.add_argument(
        "--steps",
        type=int,
        nargs="+",
        default=list(CHECK_STEPS),
        help="the environment steps compared (default: %(default)s)",
    )
    parser.add_argument(
        "--base",
        metavar="FOLDER",
        help="pool every setting on its own and compare each with the runs below FOLDER",
    )
    args = parser.parse_args(argv)
    cli.check_report(args)
    if any(step < 1 for step in args.steps):
        cli.fail(f"--steps must be positive, got {' '.join(map(str, args.steps))}")
    if args.base and not any(
        os.path.abspath(args.base) == os.path.abspath(f) for f in args.folders
    ):
        cli.fail(f"--base {args.base}: not one of the folders given")
    return args


def main(argv):
    """Read the anchor and our runs, write anchor.md, anchor.png and critic_loss.png."""
    args = parse_args(argv)
    equivalences = cli.equivalences()
    folders = with_running(args.folders) if args.include_running else args.folders
    judge = refusal_so_far if args.include_running else refusal
    if args.base:
        pools, refused = pool_by_setting(folders, args.base, equivalences, judge)
    else:
        pools, refused = pool_runs(folders, equivalences, judge)
        pools = variant_pools(pools)
    cli.skip_lines(refused)
    pools = anchored_pools(pools)
    if not pools:
        cli.fail(
            f"no usable runs of {', '.join(ANCHOR_TASKS)} below {' '.join(args.folders)}"
            + (" (unfinished runs need --include-running)" if not args.include_running else "")
        )
    try:
        anchors = {env_id: load_anchor(ANCHOR_TASKS[env_id]) for env_id in pools}
    except AnchorError as error:
        cli.fail(str(error))
    cli.make_out(args.out)
    command = cli.command_line("anchor", argv)
    text = markdown(pools, anchors, command, args.reps, args.seed, args.steps, args.out, args.base)
    cli.write_text(os.path.join(args.out, "anchor.md"), text + "\n")
    up_to = max(args.steps) if args.base else None
    figure(pools, anchors, os.path.join(args.out, "anchor.png"), args.reps, args.seed, up_to)
    critic_figure(pools, os.path.join(args.out, "critic_loss.png"), max(args.steps))
