"""How much each variant's returns move when one hyperparameter moves from the scripts' defaults.

    python -m plots sensitivity sweep/paper sweep/sensitivity --out results/sensitivity --seeds 1-5

The paper claims that PER makes DDPG less sensitive to its hyperparameters. This tool reads run
folders made at the scripts' defaults and at settings that change one flag from them, and writes
into --out:

- sensitivity.md: per task (a task is an env_id at a total_timesteps), per setting and variant,
  the final return and the AUC (analyze.py's definitions) as the IQM across seeds with its 95%
  stratified bootstrap CI, the change from the variant's default point with its CI, the fraction
  of runs that reached the task's threshold (analyze.THRESHOLDS), and P(PER > uniform) per
  setting; then D, how much less a PER variant changes than uniform, and the harm-only D, how
  much less it loses, per task and over all tasks, both with each pair left out in turn, and
  the verdict on the paper's claim; then which runs were used and which were left out;
- sensitivity.png: per task, the final return of the three variants at the defaults and at each
  setting (IQM, bars: 95% bootstrap CI), D and the harm-only D over all tasks in the caption.

Configurations. Runs are grouped by (env_id, script, total_timesteps, flags): the flags are
run_folders' (Run.flags after identify, so equivalent versions count as one) less eval_every and
eval_episodes, which change only the measurement. Inside a configuration runs pool by
run_folders.choose_group: the same canonical files and the same flags, one run per seed. The
defaults are those of each script's Args dataclass, read from its source. A configuration
whose flags equal them is the default point of its task; one that differs in exactly one flag is
that flag's setting, labelled like `--critic-l2 0`; one that differs in more is left out. A flag
that a run's version of the script did not have (not in its config.json, nor filled in by the
equivalence file) counts as at its default, and the table of runs names it. A script without a
default point on a task gets no numbers there.

The statistics. For variant v, task t and setting s, with IQM_v(s) the IQM of v's scores at s:

    scale(t) = IQM of all default-point runs of t, all variants pooled
    Δ_v(s)   = (IQM_v(s) - IQM_v(default)) / scale(t)
    S_v      = mean over the settings of |Δ_v(s)|                (v's sensitivity)
    D        = mean over the (task, setting) pairs of |Δ_uniform(s)| - |Δ_PER(s)|

    H_v      = mean over the settings of max(0, -Δ_v(s))        (v's drops: a gain counts 0)
    harm-only D = H_uniform - H_PER

D > 0: the PER variant's returns move less than uniform's; harm-only D > 0: it loses less when a
setting moves, the robustness the paper means (D counts a gain as a change). Both are also given
with each (task, setting) pair left out in turn, to show how much of them one pair makes. A pair
enters D when both variants
have at least 2 seeds at the setting and at the default (one seed has no spread to resample), and
when its task's scale is clearly above 0, its 95% CI above 0: a level near 0 would inflate every
change, and one below 0 is no unit (HalfCheetah-v5 at the defaults, where most runs fail, has an
IQM of -280). The interval of D (and of S_v, H_v, the harm-only D and the leave-one-out D) is
the 95% percentile bootstrap in which the seeds of a task are drawn once for all its cells that
ran the same seeds, so that the runs of one seed (one environment seed, one initial network)
move together; cells that ran other seeds draw on their own; the scale is recomputed in every
replicate. P(PER changes less than uniform) is the fraction of those replicates in which D > 0,
P(PER loses less) the same of the harm-only D, a replicate at 0 counting one half: bootstrap
probabilities, not p-values. The verdict on the claim, per PER variant and metric, over all
tasks: "supported" when D's interval lies above 0 (its low end > 0), "contradicted" when it
lies below 0 (its high end < 0), "not shown" otherwise; the same rule gives the harm-only
verdict. Each is computed for the final return and for the AUC.

Runs are read by run_folders (its refusals are named on stderr); --seeds and --env-ids keep
only some. Bad input prints one line on stderr, exits with code 2 and writes nothing.
"""

import dataclasses
import json
import os
import sys
import textwrap
from collections import defaultdict
from functools import cache

import matplotlib.pyplot as plt
import numpy as np

from plots import cli, figures
from plots.estimators import iqm, pooled_iqm
from plots.measures import (
    BASELINE,
    THRESHOLDS,
    VARIANTS,
    area_under_curve,
    cell,
    estimate,
    final_return,
    first_reach,
    improvement_cell,
)
from plots.provenance import ROOT, script_args
from plots.run_folders import POOL_IGNORES, flag_option, pool_by

MEASUREMENT = {"eval_every", "eval_episodes"}  # flags that change what is measured, not learned
TASK = {"env_id", "total_timesteps"}  # flags that name the task, not a setting
DEFAULT = "default"  # the setting label of a default point
METRICS = [("final", "final return", final_return), ("auc", "AUC", area_under_curve)]
MIN_PAIR_SEEDS = 2  # seeds every cell of a (task, setting) pair needs to enter D
PER_VARIANTS = [script for script in VARIANTS if script != BASELINE]


# ---------------------------------------------------------------- configurations


@cache
def script_defaults(script):
    """{flag: default} of a script's Args (provenance.script_args), the flags of POOL_IGNORES,
    TASK and MEASUREMENT left out; None where the repository has no such script."""
    if not (ROOT / f"{script}.py").exists():
        return None
    skip = POOL_IGNORES | TASK | MEASUREMENT
    return {name: default for name, (_, default) in script_args(script).items() if name not in skip}


def setting_flags(run):
    """The run's flags that a setting may change: Run.flags less TASK and MEASUREMENT."""
    return {k: v for k, v in run.flags.items() if k not in TASK | MEASUREMENT}


def configuration_key(run):
    """Runs of one configuration share this: (env_id, script, total_timesteps, flags)."""
    flags = json.dumps(setting_flags(run), sort_keys=True)
    return run.env_id, run.script, run.config["total_timesteps"], flags


def compare_with_defaults(flags, defaults):
    """(differences, unrecorded): the flags whose values differ from the defaults, as
    (order, label), and the default flags that `flags` lacks (its version had none)."""
    order = {name: i for i, name in enumerate(defaults)}
    differences = [
        ((order.get(name, len(order)), name, value), flag_option(name, value))
        for name, value in flags.items()
        if name not in defaults or defaults[name] != value
    ]
    unrecorded = [name for name in defaults if name not in flags]
    return sorted(differences), unrecorded


@dataclasses.dataclass
class Configuration:
    """One pooled configuration: its task (env_id, total_timesteps), script and setting (DEFAULT
    or a flag label), its runs, and the default flags its runs do not record."""

    task: tuple
    script: str
    setting: str
    order: tuple
    runs: list
    unrecorded: list


def classify(key, runs):
    """(Configuration, None) for a default point or a one-flag setting, (None, why) otherwise."""
    env_id, script, total, _ = key
    defaults = script_defaults(script)
    if defaults is None:
        return None, f"no {script}.py in the repository to read the defaults from"
    differences, unrecorded = compare_with_defaults(setting_flags(runs[0]), defaults)
    if len(differences) > 1:
        labels = ", ".join(label for _, label in differences)
        return None, f"differs from the defaults in {len(differences)} flags: {labels}"
    order, setting = differences[0] if differences else ((-1,), DEFAULT)
    return Configuration((env_id, total), script, setting, order, runs, unrecorded), None


@dataclasses.dataclass
class Study:
    """The configurations that enter the numbers, {task: {script: {setting: Configuration}}}
    (tasks sorted, scripts in VARIANTS order, the default first), and what was left out:
    `left_out` (task, script, setting or None, runs, why) per configuration, `refused` (path,
    reason) per run, and `default_only` {task: runs} for the tasks where no setting was changed:
    their numbers are the reproduction's, so they stay out of the tables and the figure."""

    tasks: dict
    left_out: list
    refused: list
    default_only: dict


def label(script):
    """A script's name in the tables."""
    return VARIANTS.get(script, script)


def setting_cell(setting):
    """A setting in a table: a flag in code, or "default"."""
    return DEFAULT if setting == DEFAULT else f"`{setting}`"


def script_order(script):
    """Scripts in VARIANTS' order, any other after them by name."""
    return (list(VARIANTS).index(script) if script in VARIANTS else len(VARIANTS), script)


def build_study(runs):
    """Pool `runs` into configurations and arrange them (Study)."""
    groups, refused = pool_by(runs, configuration_key)
    found, left_out = defaultdict(lambda: defaultdict(list)), []
    for key, pooled in groups.items():
        configuration, why = classify(key, pooled)
        if configuration is None:
            left_out.append(((key[0], key[2]), key[1], None, pooled, why))
        else:
            found[configuration.task][configuration.script].append(configuration)
    tasks = {}
    for task in sorted(found):
        tasks[task] = {}
        for script in sorted(found[task], key=script_order):
            settings = sorted(found[task][script], key=lambda c: c.order)
            if settings[0].setting != DEFAULT:
                why = "no default point of this script on this task"
                left_out += [(task, script, c.setting, c.runs, why) for c in settings]
                continue
            tasks[task][script] = {c.setting: c for c in settings}
    changed = {t: s for t, s in tasks.items() if any(len(c) > 1 for c in s.values())}
    default_only = {
        task: [run for c in by_script.values() for run in c[DEFAULT].runs]
        for task, by_script in tasks.items()
        if by_script and task not in changed
    }
    return Study(changed, left_out, refused, default_only)


# ---------------------------------------------------------------- the numbers


def scores(runs, metric):
    """The per-run values of one metric ("final" or "auc")."""
    function = {key: f for key, _, f in METRICS}[metric]
    return np.array([function(run) for run in runs])


def change(setting, default, axis=0):
    """The change of the IQM from the default point: IQM at the setting minus IQM at the default
    (each a list of one cell's scores)."""
    return pooled_iqm(setting, axis=axis) - pooled_iqm(default, axis=axis)


def reached_cell(task, runs):
    """'k/n' runs whose evaluation reached the task's threshold by the end."""
    threshold = THRESHOLDS[task[0]][0]
    reached = sum(first_reach(run, threshold)[2] for run in runs)
    return f"{reached}/{len(runs)}"


def setting_order(by_script):
    """The settings of one task, the default first, then in Args' order."""
    settings = {}
    for configurations in by_script.values():
        for configuration in configurations.values():
            settings.setdefault(configuration.setting, configuration.order)
    return sorted(settings, key=settings.get)


def levels(by_script, reps, seed):
    """{(script, setting, metric): (IQM, low, high)}, the cells of the table and the figure."""
    found = {}
    for script, configurations in by_script.items():
        for setting, configuration in configurations.items():
            for metric, _, _ in METRICS:
                values = [scores(configuration.runs, metric)]
                found[script, setting, metric] = estimate(pooled_iqm, values, reps=reps, seed=seed)
    return found


def task_table(task, by_script, found, reps, seed):
    """One task's table: a row per setting and variant."""
    has_threshold = task[0] in THRESHOLDS
    columns = ["setting", "variant", "seeds"]
    for _, name, _ in METRICS:
        columns += [f"{name}: IQM [95% CI]", f"{name}: change from default [95% CI]"]
    columns += ["reached threshold"] * has_threshold
    lines = ["| " + " | ".join(columns) + " |", "|---|---" + "|---:" * (len(columns) - 2) + "|"]
    for setting in setting_order(by_script):
        for script, configurations in by_script.items():
            if setting not in configurations:
                continue
            runs = configurations[setting].runs
            cells = [setting_cell(setting), label(script)]
            cells.append(str(len(runs)))
            for metric, _, _ in METRICS:
                cells.append(cell(found[script, setting, metric]))
                if setting == DEFAULT:
                    cells.append("-")
                    continue
                here = [scores(runs, metric)]
                default = [scores(configurations[DEFAULT].runs, metric)]
                cells.append(cell(estimate(change, here, default, reps=reps, seed=seed)))
            if has_threshold:
                cells.append(reached_cell(task, runs))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def improvement_table(by_script, reps, seed):
    """P(PER > uniform) at each setting where uniform and a PER variant both ran, or None."""
    if BASELINE not in by_script:
        return None
    lines = []
    for setting in setting_order(by_script):
        if setting not in by_script[BASELINE]:
            continue
        uniform = by_script[BASELINE][setting].runs
        for script, configurations in by_script.items():
            if script == BASELINE or setting not in configurations:
                continue
            cells = [setting_cell(setting), label(script)]
            for metric, _, _ in METRICS:
                per = [scores(configurations[setting].runs, metric)]
                cells.append(improvement_cell(per, [scores(uniform, metric)], reps, seed))
            lines.append("| " + " | ".join(cells) + " |")
    if not lines:
        return None
    heading = "| setting | PER variant | " + " | ".join(
        f"P(PER > uniform), {n}" for _, n, _ in METRICS
    )
    return "\n".join([heading + " |", "|---|---" + "|---:" * len(METRICS) + "|", *lines])


# ---------------------------------------------------------------- D: PER against uniform


def scale_estimate(by_script, metric, reps, seed):
    """(point, low, high) of a task's scale: the IQM of its default-point runs, the variants
    pooled, each variant's runs resampled on their own."""
    defaults = [
        scores(configurations[DEFAULT].runs, metric) for configurations in by_script.values()
    ]
    return estimate(pooled_iqm, defaults, reps=reps, seed=seed)


def pairs_for(tasks, per, metric, reps, seed):
    """The (task, setting) pairs that enter D for a PER variant: uniform and `per` both have the
    setting and the default point, each with at least MIN_PAIR_SEEDS seeds, and the task's scale
    is clearly above 0 (its CI: a level near 0 would blow the changes up, one below 0 is no
    unit). Returns (pairs, [(task, setting, why)] for the settings left out)."""
    pairs, left = [], []
    for task, by_script in tasks.items():
        scale = scale_estimate(by_script, metric, reps, seed)
        for setting in setting_order(by_script)[1:]:
            scripts = [by_script.get(script, {}) for script in (BASELINE, per)]
            cells = [
                configurations.get(s) for configurations in scripts for s in (setting, DEFAULT)
            ]
            if None in cells:
                ran = [label(s) for s, c in zip((BASELINE, per), scripts) if setting in c]
                left.append((task, setting, f"only {' and '.join(ran)} ran it"))
            elif min(len(c.runs) for c in cells) < MIN_PAIR_SEEDS:
                left.append((task, setting, f"a cell has fewer than {MIN_PAIR_SEEDS} seeds"))
            elif not scale[1] > 0:
                left.append((task, setting, f"the task's scale, {cell(scale)}, is not above 0"))
            else:
                pairs.append((task, setting))
    return pairs, left


def shift(level, scale, script, task, setting):
    """Δ_script(setting): the change of the IQM from the default point over the task's scale."""
    change_ = level(task, script, setting) - level(task, script, DEFAULT)
    return change_ / np.abs(scale(task))


def pair_changes(level, scale, pairs, per):
    """Per pair, rows (|Δ_uniform|, |Δ_PER|, uniform's drop, PER's drop): a drop is the fall
    below the default, max(0, -Δ), zero for a gain."""
    rows = []
    for task, setting in pairs:
        uniform, prioritized = (shift(level, scale, v, task, setting) for v in (BASELINE, per))
        rows.append([np.abs(uniform), np.abs(prioritized), np.maximum(0, -uniform)])
        rows[-1].append(np.maximum(0, -prioritized))
    return np.array(rows)


def d_parts(level, scale, pairs, per):
    """(D, S_uniform, S_per, harm-only D, H_uniform, H_per) from the cells' IQMs (`level`) and
    the tasks' scales, then D and the harm-only D with each pair left out in turn."""
    changes = pair_changes(level, scale, pairs, per)
    moved, harm = changes[:, 0] - changes[:, 1], changes[:, 2] - changes[:, 3]
    found = [moved.mean(axis=0), *changes[:, :2].mean(axis=0)]
    found += [harm.mean(axis=0), *changes[:, 2:].mean(axis=0)]
    if len(pairs) > 1:  # the mean of the other pairs: (sum - this pair) / (n - 1)
        for parts in (moved, harm):
            found += list((parts.sum(axis=0) - parts) / (len(pairs) - 1))
    return found


def cell_functions(keys, cells, axis):
    """level(task, script, setting): the IQM of a cell; scale(task): the IQM of all the task's
    default-point runs pooled. `cells` holds the scores of each of `keys`, runs along `axis`."""
    where = {key: i for i, key in enumerate(keys)}

    def level(task, script, setting):
        return iqm(cells[where[task, script, setting]], axis=axis)

    def scale(task):
        defaults = [cells[i] for (t, _, s), i in where.items() if t == task and s == DEFAULT]
        return pooled_iqm(defaults, axis=axis)

    return level, scale


def d_cells(tasks, pairs, per, metric):
    """(keys, scores, seeds): the cells D reads, (task, script, setting), every default point of
    each task of `pairs` among them (the scale), their per-run scores and seeds, by seed."""
    keys = []
    for task in dict.fromkeys(task for task, _ in pairs):
        keys += [(task, script, DEFAULT) for script in tasks[task]]
    keys += [(task, script, setting) for task, setting in pairs for script in (BASELINE, per)]
    runs = [sorted(tasks[t][s][p].runs, key=lambda run: run.seed) for t, s, p in keys]
    return keys, [scores(r, metric) for r in runs], [tuple(run.seed for run in r) for r in runs]


def seed_resamples(keys, values, seeds, reps, seed):
    """Each cell's scores in `reps` resamples of the seeds, (reps, runs): the seeds are drawn
    once per task for all its cells that ran the same seeds, so the runs of one seed move
    together (they share the seed's environment and initial weights); cells of other seeds
    draw on their own."""
    rng = np.random.default_rng(seed)
    draws = {}
    for (task, _, _), ran in zip(keys, seeds):
        if (task, ran) not in draws:
            draws[task, ran] = rng.integers(len(ran), size=(reps, len(ran)))
    return [cell[draws[key[0], ran]] for key, cell, ran in zip(keys, values, seeds)]


D_PARTS = ["d", "s_uniform", "s_per", "harm", "h_uniform", "h_per"]


def d_estimate(tasks, pairs, per, metric, reps, seed):
    """D, the sensitivities S, the harm-only D and its H with their 95% CIs ({"d", "s_uniform",
    "s_per", "harm", "h_uniform", "h_per"}: (point, low, high)), D and the harm-only D with each
    pair left out ("d_without", "harm_without": {pair: (point, low, high)}, with 2+ pairs),
    P(PER changes less than uniform) ("p") and loses less ("p_harm"), the number of pairs in
    which PER moved less at the point estimate ("fewer") and each task's scale ("scale")."""
    keys, values, seeds = d_cells(tasks, pairs, per, metric)
    resampled = seed_resamples(keys, values, seeds, reps, seed)
    replicates = np.stack(d_parts(*cell_functions(keys, resampled, 1), pairs, per), axis=-1)
    low, high = np.percentile(replicates, [2.5, 97.5], axis=0)
    level, scale = cell_functions(keys, values, 0)
    point = d_parts(level, scale, pairs, per)
    found = [(float(point[i]), low[i], high[i]) for i in range(len(point))]
    result = dict(zip(D_PARTS, found))
    left = found[len(D_PARTS) :]
    result["d_without"] = dict(zip(pairs, left[: len(left) // 2]))
    result["harm_without"] = dict(zip(pairs, left[len(left) // 2 :]))
    for name, column in (("p", 0), ("p_harm", 3)):
        d = replicates[:, column]
        result[name] = float(np.mean(d > 0) + 0.5 * np.mean(d == 0))  # a tie counts one half
    result["fewer"] = sum(d_parts(level, scale, [pair], per)[0] > 0 for pair in pairs)
    result["scale"] = {task: float(scale(task)) for task, _ in pairs}
    return result


def verdict(low, high):
    """The verdict on the claim from D's 95% interval."""
    if low > 0:
        return "supported"
    if high < 0:
        return "contradicted"
    return "not shown"


def task_name(task):
    """'Hopper-v5, 100,000 steps'."""
    return f"{task[0]}, {task[1]:,} steps"


D_COLUMNS = [
    "PER variant",
    "task",
    "settings",
    "scale",
    "S uniform [95% CI]",
    "S PER [95% CI]",
    "D [95% CI]",
    "P(PER changes less)",
    "PER changes less in",
]


def d_row(name, result, pairs, per):
    """One row of a D table."""
    scales = result["scale"].values()
    cells = [
        label(per),
        name,
        str(len(pairs)),
        f"{next(iter(scales)):,.0f}" if len(scales) == 1 else "-",
    ]
    cells += [cell(result[key], 3) for key in ("s_uniform", "s_per", "d")]
    cells += [f"{result['p']:.3f}", f"{result['fewer']} of {len(pairs)}"]
    return "| " + " | ".join(cells) + " |"


HARM_COLUMNS = [
    "PER variant",
    "task",
    "settings",
    "H uniform [95% CI]",
    "H PER [95% CI]",
    "harm-only D [95% CI]",
    "P(PER loses less)",
]


def harm_row(name, result, pairs, per):
    """One row of a harm-only table."""
    cells = [label(per), name, str(len(pairs))]
    cells += [cell(result[key], 3) for key in ("h_uniform", "h_per", "harm")]
    return "| " + " | ".join(cells + [f"{result['p_harm']:.3f}"]) + " |"


def without_rows(result, per):
    """The leave-one-out rows of one PER variant: D and the harm-only D without each pair."""
    return [
        f"| {label(per)} | {task_name(task)}, `{setting}` | {cell(d, 3)} "
        f"| {cell(result['harm_without'][task, setting], 3)} |"
        for (task, setting), d in result["d_without"].items()
    ]


def d_table(tasks, metric, reps, seed):
    """(the D, harm-only and leave-one-out tables of one metric, {PER variant: the d_estimate
    over all tasks, or None without pairs}, lines on the settings left out of D)."""
    lines = ["| " + " | ".join(D_COLUMNS) + " |", "|---|---" + "|---:" * 7 + "|"]
    harm = ["| " + " | ".join(HARM_COLUMNS) + " |", "|---|---" + "|---:" * 5 + "|"]
    without = [
        "| PER variant | pair left out | D without it [95% CI] | harm-only D without it [95% CI] |",
        "|---|---|---:|---:|",
    ]
    overall, left_out = {}, []
    for per in PER_VARIANTS:
        pairs, left = pairs_for(tasks, per, metric, reps, seed)
        left_out += [f"- {label(per)}, {task_name(t)}, `{s}`: {why}." for t, s, why in left]
        by_task = defaultdict(list)
        for pair in pairs:
            by_task[pair[0]].append(pair)
        rows = [(task_name(t), some) for t, some in by_task.items()]
        results = [d_estimate(tasks, some, per, metric, reps, seed) for _, some in rows]
        if len(by_task) > 1:
            rows.append(("all tasks", pairs))
            results.append(d_estimate(tasks, pairs, per, metric, reps, seed))
        overall[per] = results[-1] if results else None
        lines += [d_row(name, result, some, per) for (name, some), result in zip(rows, results)]
        harm += [harm_row(name, result, some, per) for (name, some), result in zip(rows, results)]
        without += without_rows(results[-1], per) if results else []
    if len(lines) == 2:
        text = "No setting has runs of both uniform and a PER variant beside their default points."
        return text, overall, left_out
    text = "\n".join(lines) + "\n\nCounting only the drops below the default:\n\n" + "\n".join(harm)
    if len(without) > 2:
        text += "\n\nWith each pair left out in turn, over all the other pairs:\n\n"
        text += "\n".join(without)
    return text, overall, left_out


def without_range(result):
    """'from a to b, every interval holding 0' (or how many do not) over the leave-one-out D."""
    found = list(result["d_without"].values())
    if not found:
        return ""
    points = [d[0] for d in found]
    clear = sum(verdict(*d[1:]) != "not shown" for d in found)
    holding = "every interval holding 0" if not clear else f"{clear} intervals clear of 0"
    return f"; with one pair left out D is {min(points):.3f} to {max(points):.3f}, {holding}"


def verdict_lines(overall_by_metric):
    """One line per PER variant: the verdict on each metric, from D and from the harm-only D."""
    lines = []
    for per in PER_VARIANTS:
        parts = []
        for (_, name, _), overall in zip(METRICS, overall_by_metric):
            result = overall[per]
            if result is None:
                parts.append(f"{name} not shown (no setting to compare)")
                continue
            d, harm = result["d"], result["harm"]
            parts.append(
                f"{name} **{verdict(*d[1:])}**, D = {cell(d, 3)}, harm-only D = {cell(harm, 3)} "
                f"(**{verdict(*harm[1:])}**){without_range(result)}"
            )
        lines.append(f"- {label(per)}: " + "; ".join(parts) + ".")
    return "\n".join(lines)


def caption(overall_by_metric):
    """The figure's caption: D and the harm-only D of each PER variant on the final return."""
    lines = []
    for per in PER_VARIANTS:
        result = overall_by_metric[0][per]
        if result is not None:
            d, harm = result["d"], result["harm"]
            lines.append(
                f"{label(per)}: D = {cell(d, 3)} ({verdict(*d[1:])}), harm-only D = "
                f"{cell(harm, 3)} ({verdict(*harm[1:])}){without_range(result)}"
            )
    return "\n".join(lines)


# ---------------------------------------------------------------- sensitivity.md


def code_of(configuration):
    """The canonical blob of the script its runs ran (12 characters), or a note."""
    files = configuration.runs[0].files
    if files is None:
        return "none (no provenance)"
    return (files.get(f"{configuration.script}.py") or "unrecorded")[:12]


def code_difference(run, default):
    """How the files a setting's run ran differ from those of its default point, or None."""
    if run.files == default.files:
        return None
    if run.files is None or default.files is None:
        return "one of them has no provenance"
    return "; ".join(
        f"{name} {run.files.get(name) or 'unrecorded'} where the default point ran "
        f"{default.files.get(name) or 'unrecorded'}"
        for name in sorted(set(run.files) | set(default.files))
        if run.files.get(name) != default.files.get(name)
    )


def code_warnings(tasks):
    """One line per setting whose runs ran other files than its variant's default point (versions
    not recorded as equivalent): its change mixes the setting with the change of code."""
    lines = []
    for task, by_script in tasks.items():
        for script, configurations in by_script.items():
            default = configurations[DEFAULT].runs[0]
            for setting, configuration in configurations.items():
                difference = code_difference(configuration.runs[0], default)
                if difference:
                    lines.append(f"{task_name(task)}, {label(script)}, `{setting}`: {difference}")
    return lines


def task_section(task, by_script, missing, reps, seed):
    """One task's heading, its table, its P(PER > uniform) table and the scripts without a default
    point."""
    threshold = THRESHOLDS.get(task[0])
    heading = f"### {task_name(task)}: threshold "
    heading += f"{threshold[0]:,}" if threshold else "none (task not in THRESHOLDS)"
    parts = [heading]
    if by_script:
        found = levels(by_script, reps, seed)
        parts.append(task_table(task, by_script, found, reps, seed))
        improvement = improvement_table(by_script, reps, seed)
        if improvement:
            parts += ["P(PER > uniform) at each setting:", improvement]
    for script, settings in missing.items():
        listed = ", ".join(f"`{s}`" for s in settings)
        parts.append(f"{label(script)} has no default point here: no numbers for {listed}.")
    return "\n\n".join(parts)


def runs_section(study, not_used):
    """Which configurations went into the numbers, and what was left out and why."""
    lines = [
        "| task | variant | setting | seeds | script blob "
        "| flags not recorded (read as the default) |",
        "|---|---|---|---|---|---|",
    ]
    for task, by_script in study.tasks.items():
        for script, configurations in by_script.items():
            for setting, configuration in configurations.items():
                seeds = ", ".join(str(run.seed) for run in configuration.runs)
                unrecorded = ", ".join(configuration.unrecorded) or "-"
                cells = [task_name(task), label(script), setting, seeds, code_of(configuration)]
                lines.append("| " + " | ".join(cells + [unrecorded]) + " |")
    if study.left_out:
        lines += ["", "Configurations left out:", ""]
        for task, script, setting, runs, why in study.left_out:
            seeds = ", ".join(str(run.seed) for run in runs)
            where = f"{task_name(task)}, {label(script)}" + (f", `{setting}`" if setting else "")
            lines.append(f"- {where} (seeds {seeds}): {why}.")
    if study.default_only:
        lines += ["", "Tasks with their default point only (no setting changed), not used:", ""]
        for task, runs in study.default_only.items():
            lines.append(f"- {task_name(task)}: {len(runs)} runs.")
    if study.refused:
        lines += ["", "Runs refused:", ""]
        lines += [f"- `{os.path.basename(path)}`: {reason}" for path, reason in study.refused]
    if not_used:
        lines += ["", not_used]
    return "\n".join(lines)


def d_tables(study, reps, seed):
    """d_table of each metric, in METRICS' order."""
    return [d_table(study.tasks, metric, reps, seed) for metric, _, _ in METRICS]


def markdown(study, command, reps, seed, not_used="", tables=None):
    """The whole of sensitivity.md (`tables`: d_tables, computed here if not given)."""
    missing = defaultdict(lambda: defaultdict(list))
    for task, script, setting, _, why in study.left_out:
        if setting is not None:  # a setting without its default point
            missing[task][script].append(setting)
    tasks = sorted(set(study.tasks) | set(missing))
    sections = [task_section(t, study.tasks.get(t, {}), missing[t], reps, seed) for t in tasks]
    tables = tables or d_tables(study, reps, seed)
    d_parts_md = []
    for (_, name, _), (table, _, left_out) in zip(METRICS, tables):
        d_parts_md += [f"### {name[0].upper()}{name[1:]}", table]
        if left_out:
            d_parts_md += ["Left out of D:\n\n" + "\n".join(dict.fromkeys(left_out))]
    warnings = [
        f"**Other code than the default point.** {line}." for line in code_warnings(study.tasks)
    ]
    return "\n\n".join(
        [
            "# Sensitivity to one hyperparameter at a time",
            f"Made by `{command}`. A task is an environment at a number of steps; its default "
            "point is the configuration at the scripts' defaults (their `Args`), and each setting "
            "changes one flag from them. Each cell: the interquartile mean (IQM) across seeds, "
            f"then its 95% percentile bootstrap confidence interval (nominal; under-covers at 5 "
            f"seeds), stratified ({reps} resamples of the seeds, seed {seed}). Final return: the "
            "mean of a run's last 3 evaluations; AUC: its mean evaluation return (as in "
            "analyze.py). Change from default: the IQM at the setting minus the IQM at the same "
            "variant's default point, both cells' seeds resampled independently. Reached "
            "threshold: the runs whose evaluation reached the task's threshold by the end.",
            *warnings,
            "## Per task",
            *sections,
            "## Does PER change less than uniform?",
            "Per task t and setting s, the change of variant v is Δ_v(s) = (IQM_v(s) - "
            "IQM_v(default)) / scale(t), where the scale is the IQM of all the task's "
            "default-point runs, the variants pooled. S (sensitivity): the mean over the settings "
            "of |Δ_v(s)|. D: the mean over the (task, setting) pairs of |Δ_uniform(s)| - "
            "|Δ_PER(s)|, so D > 0 when the PER variant's returns move less than uniform's. A "
            f"pair enters when both variants have the setting and the default point with "
            f"{MIN_PAIR_SEEDS}+ seeds each, and the task's scale is clearly above 0 (its 95% CI "
            "above 0; near 0 it would inflate every change). D counts a gain as much as a "
            "loss; the harm-only D counts only the drops below the default: H_v, the mean over "
            "the settings of max(0, -Δ_v(s)) (zero for a gain), and harm-only D = H_uniform - "
            "H_PER, > 0 when the PER variant loses less than uniform when a setting moves. With "
            "one pair left out: D (and the harm-only D) over all the other pairs, one row per "
            "pair, which shows how much of D one pair makes. Brackets: 95% bootstrap CI; in each "
            "resample the seeds of a task are drawn once for all its cells that ran the same "
            "seeds, so the runs of one seed move together (they share the seed's environments "
            "and initial weights; cells that ran other seeds draw on their own), and the scale "
            "is recomputed. P(PER changes less), P(PER loses less): the fraction of those "
            "resamples in which D > 0, the harm-only D > 0 (0 counts one half), a bootstrap "
            "probability, not a p-value. PER changes less in: the pairs with |Δ_PER| < "
            "|Δ_uniform| at the point estimate.",
            *d_parts_md,
            "## Claim 6: PER makes DDPG less sensitive to its hyperparameters",
            "The rule, per PER variant and metric, on D over all tasks: **supported** when D's "
            "95% CI lies above 0 (its low end > 0), **contradicted** when it lies below 0 (its "
            "high end < 0), **not shown** otherwise; the same rule on the harm-only D.",
            verdict_lines([overall for _, overall, _ in tables]),
            "## Runs",
            runs_section(study, not_used),
        ]
    )


# ---------------------------------------------------------------- sensitivity.png


def figure(study, path, reps, seed, note=""):
    """Per task a row: the final return of each variant at the defaults and at each setting,
    side by side (IQM, bars: 95% bootstrap CI), each variant's default level dotted; `note`
    (caption: D over all tasks) under the title."""
    tasks = study.tasks
    width = max(len(setting_order(by_script)) for by_script in tasks.values())
    size = (max(7, 1.8 * width), 3.4 * len(tasks) + 0.6)
    wrapped = [part for line in note.splitlines() for part in textwrap.wrap(line, 12 * size[0])]
    size = (size[0], size[1] + 0.2 * len(wrapped))
    fig, axes = plt.subplots(len(tasks), 1, figsize=size, layout="constrained")
    for ax, (task, by_script) in zip(np.atleast_1d(axes), tasks.items()):
        settings = setting_order(by_script)
        found = levels(by_script, reps, seed)
        offsets = np.linspace(-0.25, 0.25, len(by_script))
        for offset, script in zip(offsets, by_script):
            x = [i + offset for i, s in enumerate(settings) if s in by_script[script]]
            cells = [found[script, s, "final"] for s in settings if s in by_script[script]]
            point, low, high = (np.array(values) for values in zip(*cells))
            spread = np.nan_to_num([point - low, high - point])  # no bar for a single seed
            line_color = figures.color(script, VARIANTS)
            ax.errorbar(x, point, spread, fmt="o", capsize=3, color=line_color, label=label(script))
            ax.axhline(point[0], color=line_color, ls=":", lw=1)
        ax.set_xticks(range(len(settings)), settings, fontsize=8)
        ax.set_xlim(-0.6, len(settings) - 0.4)
        ax.set(title=task_name(task), ylabel="final return")
        ax.legend(fontsize=8)
    fig.suptitle(
        "Final return at the defaults and with one setting changed\n"
        "IQM across seeds, bars: 95% bootstrap CI; dotted: each variant's default"
        + "".join(f"\n{line}" for line in ["Final return over all tasks:"] * bool(note) + wrapped),
        fontsize=9 if note else None,
    )
    figures.save(fig, path)


# ---------------------------------------------------------------- the command


def parse_args(argv):
    """The command line; bad input fails with one line. args.seeds: a set, or None for all."""
    parser = cli.report_parser(__doc__.splitlines()[0], "sensitivity.md and sensitivity.png")
    parser.add_argument(
        "--seeds", nargs="+", help="the seeds to use: 1-5, or 1 3 5, or 1-3 7 (default: all)"
    )
    cli.add_env_ids(parser)
    args = parser.parse_args(argv)
    cli.check_report(args)
    args.seeds = set(cli.parse_seeds(args.seeds)) if args.seeds is not None else None
    return args


def read_runs(folders, seeds, env_ids):
    """The usable runs of the chosen seeds and tasks, the refused runs, and a line on the runs
    not chosen ("" if none)."""
    runs, refused = cli.usable(folders)
    chosen = [run for run in cli.of_env_ids(runs, env_ids) if seeds is None or run.seed in seeds]
    if not chosen:
        cli.fail("no usable run of the chosen --seeds and --env-ids")
    left = len(runs) - len(chosen)
    not_used = (
        f"{left} usable runs of other seeds or tasks (--seeds, --env-ids) not used." if left else ""
    )
    return chosen, refused, not_used


def main(argv):
    """Read, pool and classify the runs; write sensitivity.md and sensitivity.png."""
    args = parse_args(argv)
    runs, refused, not_used = read_runs(args.folders, args.seeds, args.env_ids)
    study = build_study(runs)
    study.refused = refused + study.refused
    for task, script, setting, _, why in study.left_out:
        where = f"{task_name(task)}, {label(script)}" + (f", {setting}" if setting else "")
        print(f"leave out {where}: {why}", file=sys.stderr)
    if not study.tasks and study.default_only:
        cli.fail("no setting changed from a default point: every run is at the scripts' defaults")
    if not study.tasks:
        cli.fail("no configuration is the default point of its task (reasons above)")
    for line in code_warnings(study.tasks):
        print(f"warning: other code than the default point: {line}", file=sys.stderr)
    cli.make_out(args.out)
    command = cli.command_line("sensitivity", argv)
    tables = d_tables(study, args.reps, args.seed)
    text = markdown(study, command, args.reps, args.seed, not_used, tables)
    cli.write_text(os.path.join(args.out, "sensitivity.md"), text + "\n")
    path = os.path.join(args.out, "sensitivity.png")
    figure(study, path, args.reps, args.seed, caption([overall for _, overall, _ in tables]))
