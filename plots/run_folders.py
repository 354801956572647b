"""Find run folders, read what each run wrote, and decide which runs may be pooled.

A run folder is `{env_id}__{script}__{seed}__{unix_time}/` holding config.json, eval.csv,
progress.csv and, in newer runs, replay_counts.csv. A run is refused (named on stderr, with the
reason) when

- its config.json has no "provenance" (unless allow_no_provenance: the older runs have none);
- its provenance says script_dirty: the script had uncommitted changes, so its text is unknown;
- its eval.csv does not reach config.json's total_timesteps: the run is incomplete;
- a file is missing or unreadable.

The runs of one (env_id, script) are pooled only when they ran the same script text (the same
provenance script_blob; a later commit that leaves the script alone is fine) with the same flags
apart from the seed and the settings that do not change what is learned (POOL_IGNORES). When they
split into several such groups, the group with the most runs is kept (on a tie, the one with the
newest run) and the others are refused with the reason. Two runs of one seed in the kept group:
the newest is kept.
"""

import csv
import json
import os
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

# config.json keys that may differ between pooled runs: the seed, where the run wrote its files,
# its recording of which code ran, and settings that change the speed or the outputs only.
POOL_IGNORES = {"seed", "runs_dir", "provenance", "capture_video", "save_model", "threads"}


class RunError(Exception):
    """A run folder that cannot be read: the message says why."""


@dataclass
class Run:
    """What one run wrote. `evals` and `progress` map each CSV column to a float array (NaN
    where a cell is empty); `replay_counts` has rows (times replayed, transitions), or is None
    when the run has no replay_counts.csv."""

    path: str
    env_id: str
    script: str
    seed: int
    unix_time: int
    config: dict
    evals: dict
    progress: dict
    replay_counts: np.ndarray | None

    @property
    def blob(self):
        """The git blob hash of the script as run, None without provenance."""
        return self.config.get("provenance", {}).get("script_blob")


def episodes_finished(run, steps):
    """How many training episodes had ended by each of `steps` (an episode ending at step s is
    logged in progress.csv with global_step s, before the evaluation at step s)."""
    return np.searchsorted(run.progress["global_step"], steps, side="right")


def find_run_dirs(folders):
    """Every folder below `folders` (or one of them) named like a run and holding config.json,
    except below folders whose names start with "_": the sweep keeps the runs it has not
    finished in `_running/`."""
    found = []
    for folder in folders:
        for root, dirs, files in os.walk(folder):
            dirs[:] = [name for name in dirs if not name.startswith("_")]
            if "config.json" in files and len(os.path.basename(root).split("__")) == 4:
                found.append(root)
    return sorted(found)


def read_columns(path):
    """A CSV file as {column: float array}, empty cells as NaN."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        names = reader.fieldnames or []
    return {name: np.array([float(row[name] or "nan") for row in rows]) for name in names}


def load_run(path):
    """Read one run folder; raise RunError if a file is missing or malformed."""
    env_id, script, seed, unix_time = os.path.basename(path).split("__")
    try:
        with open(os.path.join(path, "config.json")) as f:
            config = json.load(f)
        evals = read_columns(os.path.join(path, "eval.csv"))
        progress = read_columns(os.path.join(path, "progress.csv"))
        counts_path = os.path.join(path, "replay_counts.csv")
        replay_counts = None
        if os.path.exists(counts_path):
            counts = read_columns(counts_path)
            replay_counts = np.stack([counts["replays"], counts["transitions"]], axis=1)
        seed, unix_time = int(seed), int(unix_time)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise RunError(f"unreadable ({type(error).__name__}: {error})") from None
    for name, columns, needed in [
        ("eval.csv", evals, ["global_step", "eval_return_mean"]),
        ("progress.csv", progress, ["global_step", "sps"]),
    ]:
        if any(column not in columns for column in needed):
            raise RunError(f"{name} lacks one of the columns {', '.join(needed)}")
    return Run(path, env_id, script, seed, unix_time, config, evals, progress, replay_counts)


def refusal(run, allow_no_provenance):
    """Why `run` must not be used on its own merits, or None if it may."""
    provenance = run.config.get("provenance")
    if provenance is None and not allow_no_provenance:
        return "no provenance in config.json (pass --allow-no-provenance to use such runs)"
    if provenance is not None and provenance.get("script_dirty") is not False:
        return "provenance does not say script_dirty: false (uncommitted changes to the script)"
    steps = run.evals["global_step"]
    total = run.config.get("total_timesteps")
    if total is None:
        return "config.json has no total_timesteps"
    if len(steps) == 0 or steps[-1] < total:
        reached = int(steps[-1]) if len(steps) else 0
        return f"incomplete: eval.csv reaches step {reached} of total_timesteps {total}"
    return None


def pool_key(run):
    """Runs may be pooled when this is the same: the script's text and the flags that matter."""
    flags = {key: value for key, value in run.config.items() if key not in POOL_IGNORES}
    return run.blob, json.dumps(flags, sort_keys=True)


def describe_difference(run, kept):
    """Why `run` differs from `kept`, the first run of the kept group."""
    if run.blob != kept.blob:
        return f"script_blob {run.blob} differs from {kept.blob}"
    keys = set(run.config) | set(kept.config)
    changed = sorted(k for k in keys - POOL_IGNORES if run.config.get(k) != kept.config.get(k))
    return "flags differ: " + ", ".join(f"{k}={run.config.get(k)!r}" for k in changed)


def choose_group(runs):
    """Split one (env_id, script)'s runs into pool groups; return (kept runs, refusals)."""
    groups = defaultdict(list)
    for run in runs:
        groups[pool_key(run)].append(run)
    kept = max(groups.values(), key=lambda g: (len(g), max(r.unix_time for r in g)))
    refused = []
    for group in groups.values():
        if group is not kept:
            reason = describe_difference(group[0], kept[0])
            refused += [(run.path, f"{reason} (kept: {len(kept)} runs)") for run in group]
    by_seed = defaultdict(list)
    for run in kept:
        by_seed[run.seed].append(run)
    pooled = []
    for seed_runs in by_seed.values():
        seed_runs.sort(key=lambda r: r.unix_time)
        pooled.append(seed_runs[-1])
        refused += [(r.path, f"another run of seed {r.seed} is newer") for r in seed_runs[:-1]]
    return sorted(pooled, key=lambda r: r.seed), refused


def pool_runs(folders, allow_no_provenance=False):
    """Load and pool every run below `folders`.

    Returns ({env_id: {script: [runs]}}, [(path, reason) for each refused run]).
    """
    candidates, refused = defaultdict(list), []
    for path in find_run_dirs(folders):
        try:
            run = load_run(path)
        except RunError as error:
            refused.append((path, str(error)))
            continue
        reason = refusal(run, allow_no_provenance)
        if reason:
            refused.append((path, reason))
        else:
            candidates[run.env_id, run.script].append(run)
    pools = defaultdict(dict)
    for (env_id, script), runs in sorted(candidates.items()):
        pools[env_id][script], group_refusals = choose_group(runs)
        refused += group_refusals
    return dict(pools), refused
