"""Find run folders, read what each run wrote, and decide which runs may be pooled.

A run folder is `{env_id}__{script}__{seed}__{unix_time}/` holding config.json, eval.csv,
progress.csv and, in newer runs, replay_counts.csv. A run is refused (named on stderr, with the
reason) when

- a file is missing or unreadable, or a row of a CSV file has more or fewer fields than its header
  (a half-written row), or a cell holds anything but a finite number (only progress.csv's columns
  outside ALWAYS_LOGGED may be empty: the losses and replay diagnostics before the first update);
- progress.csv has no rows (the run ended before its first episode), or config.json's
  total_timesteps is not a whole number;
- its eval.csv does not reach total_timesteps: the run is incomplete;
- its provenance says script_dirty, or names files in "dirty": they had uncommitted changes when
  it started, so their text is unknown.

A run's identity is the project files it imported (its provenance "files", each a git blob) and
its flags apart from the seed and the settings that do not change what is learned (POOL_IGNORES).
A blob recorded as equivalent to an older one (the equivalence file, EQUIVALENCES) counts as that
older one, and a flag that the newer version added is filled in, with the value that reproduces the
old behaviour, for the runs that lack it. The runs of one (env_id, script) are pooled only when
their identities agree. When they split into several groups, the group with the most runs is kept
(on a tie, the one with the newest run), a group with provenance always before one without, and
the others are refused with the reason. Two runs of one seed in the kept group: the newest is kept.
Runs without provenance (the scripts run by hand, not by the sweep) are used, marked, and
never pooled with runs that have it. `pool_runs` keeps one group per (env_id, script); `pool_by`
applies the same rules to groups of another key (plots/sensitivity.py: one per configuration).
"""

import csv
import json
import math
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Which versions of the project's files give the same runs: see read_equivalences.
EQUIVALENCES = Path(__file__).resolve().parent.parent / "sweep" / "equivalent_versions.json"

# config.json keys that may differ between pooled runs: the seed, where the run wrote its files,
# its recording of which code ran, and settings that change the speed or the outputs only.
POOL_IGNORES = {"seed", "runs_dir", "provenance", "capture_video", "save_model", "threads"}

# The project files each script imports besides itself, for the runs whose provenance predates
# its "files" record (which then names only the script). Checked at the three script blobs of
# the committed sweep/paper/ (`git cat-file -p BLOB | grep import`): the PER scripts import
# sumtree.py, uniform none. Their blobs are the equivalence file's "legacy_files".
LEGACY_IMPORTS = {"ddpg_per_proportional": ("sumtree.py",), "ddpg_per_rank": ("sumtree.py",)}

# progress.csv columns that every row fills; the others may be empty.
ALWAYS_LOGGED = {"global_step", "episodic_return", "episodic_length", "sps"}
# The columns the analysis cannot do without, per file.
NEEDED = {"eval.csv": ["global_step", "eval_return_mean"], "progress.csv": ["global_step", "sps"]}


class RunError(Exception):
    """A run folder that cannot be read: the message says why."""


class EquivalenceError(Exception):
    """An equivalence file that cannot be used: the message says why."""


@dataclass
class Run:
    """What one run wrote. `evals` and `progress` map each CSV column to a float array (NaN
    where a progress.csv cell is empty); `replay_counts` has rows (times replayed, transitions),
    or is None when the run has no replay_counts.csv. `files` ({file: canonical blob}, None
    without provenance) and `flags` (config.json less POOL_IGNORES, with the flags of equivalent
    versions filled in) are what pooling compares; they are set by `identify`."""

    path: str
    env_id: str
    script: str
    seed: int
    unix_time: int
    config: dict
    evals: dict
    progress: dict
    replay_counts: np.ndarray | None
    files: dict | None = None
    flags: dict = field(default_factory=dict)

    @property
    def provenance(self):
        """config.json's provenance, None for a run made without the sweep runner."""
        return self.config.get("provenance")

    @property
    def blob(self):
        """The git blob hash of the script as run, None without provenance."""
        return (self.provenance or {}).get("script_blob")


def episodes_finished(run, steps):
    """How many training episodes had ended by each of `steps` (an episode ending at step s is
    logged in progress.csv with global_step s, before the evaluation at step s)."""
    return np.searchsorted(run.progress["global_step"], steps, side="right")


def flag_option(name, value):
    """A flag as on the command line: `--critic-l2 0`, `--tau 0.005`, `--no-cuda`."""
    flag = "--" + name.replace("_", "-")
    if isinstance(value, bool):
        return flag if value else f"--no-{flag[2:]}"
    return f"{flag} {value:g}" if isinstance(value, float) else f"{flag} {value}"


RUN_FILES = {"config.json", "eval.csv", "progress.csv"}


def is_run_name(name):
    """Whether a folder is named as the scripts name a run folder: env__script__seed__time."""
    parts = name.split("__")
    return len(parts) == 4 and parts[2].isdigit() and parts[3].isdigit()


def find_run_dirs(folders):
    """(run folders, skipped): every folder below `folders` (or one of them) named like a run
    and holding config.json, and (path, why) for every other folder that looks like a run (its
    name, or a file a run writes) but is not one. Folders whose names start with "_" are not
    searched: the sweep keeps the runs it has not finished in `_running/`."""
    found, skipped = [], []
    for folder in folders:
        for root, dirs, files in os.walk(folder):
            dirs[:] = sorted(name for name in dirs if not name.startswith("_"))
            named, holds = is_run_name(os.path.basename(root)), RUN_FILES & set(files)
            if named and "config.json" in files:
                found.append(root)
            elif named:
                skipped.append((root, "a run folder without config.json"))
            elif holds:
                why = f"holds {', '.join(sorted(holds))} but is not named env__script__seed__time"
                skipped.append((root, why))
    return sorted(found), sorted(skipped)


# ---------------------------------------------------------------- reading one run


def number(text, where, may_be_empty):
    """The finite number in a CSV cell; NaN for an empty cell where that is allowed."""
    if text == "" and may_be_empty:
        return math.nan
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise RunError(f"{where}: {repr(text) if text else 'empty'} where a finite number belongs")
    return value


def read_columns(path, filled=None):
    """A CSV file as {column: float array}. Every cell must hold a finite number, except that
    the cells of columns outside `filled` (None: every column is filled) may be empty, read as
    NaN. Line numbers count the header as line 1."""
    name = os.path.basename(path)
    with open(path, newline="") as f:
        header, *rows = list(csv.reader(f)) or [[]]
    filled = header if filled is None else filled
    columns = {column: [] for column in header}
    for line, row in enumerate(rows, start=2):
        if not row:
            continue  # a blank line
        if len(row) != len(header):
            raise RunError(
                f"{name} line {line}: {len(row)} fields where the header has {len(header)} "
                "(a half-written row)"
            )
        for column, text in zip(header, row):
            where, may_be_empty = f"{name} line {line}, column {column}", column not in filled
            columns[column].append(number(text, where, may_be_empty))
    return {column: np.array(values, dtype=float) for column, values in columns.items()}


def read_config(path):
    """config.json as a dict."""
    with open(os.path.join(path, "config.json")) as f:
        config = json.load(f)
    if not isinstance(config, dict):
        raise RunError("config.json does not hold a JSON object")
    return config


def read_replay_counts(path):
    """replay_counts.csv as rows (times replayed, transitions), None where the run has none."""
    counts_path = os.path.join(path, "replay_counts.csv")
    if not os.path.exists(counts_path):
        return None
    counts = read_columns(counts_path)
    return np.stack([counts["replays"], counts["transitions"]], axis=1)


def load_run(path):
    """Read one run folder; raise RunError if a file is missing or malformed. The task is
    config.json's env_id (a namespaced id, ns/Name-v0, puts the folder one level down)."""
    _, script, seed, unix_time = os.path.basename(path).split("__")
    try:
        config = read_config(path)
        evals = read_columns(os.path.join(path, "eval.csv"))
        progress = read_columns(os.path.join(path, "progress.csv"), filled=ALWAYS_LOGGED)
        replay_counts = read_replay_counts(path)
        seed, unix_time, env_id = int(seed), int(unix_time), str(config["env_id"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise RunError(f"unreadable ({type(error).__name__}: {error})") from None
    for name, columns in [("eval.csv", evals), ("progress.csv", progress)]:
        if any(column not in columns for column in NEEDED[name]):
            raise RunError(f"{name} lacks one of the columns {', '.join(NEEDED[name])}")
    if len(progress["global_step"]) == 0:
        raise RunError("progress.csv has no rows: the run ended before its first episode")
    if "replay_age" in progress and replay_counts is None:  # both came with the diagnostics
        raise RunError("replay_counts.csv is missing: the run did not write its last file")
    return Run(path, env_id, script, seed, unix_time, config, evals, progress, replay_counts)


def provenance_refusal(provenance):
    """Why a run's provenance does not say which code it ran, or None if it does."""
    if not isinstance(provenance, dict):
        return "config.json's provenance is not a JSON object"
    if provenance.get("script_dirty") is not False:
        return "provenance does not say script_dirty: false (uncommitted changes to the script)"
    dirty = provenance.get("dirty", [])
    if dirty:
        return f"provenance dirty: {', '.join(map(str, dirty))} had uncommitted changes"
    files = provenance.get("files", {})
    if not isinstance(files, dict) or not all(isinstance(b, str) for b in files.values()):
        return "provenance files is not a JSON object of file: blob"
    return None


def step_refusal(name, steps, total):
    """Why a log's steps are not those of one run of `total` steps, or None."""
    if len(steps) > 1 and not (np.diff(steps) > 0).all():
        i = int(np.flatnonzero(np.diff(steps) <= 0)[0])
        return (
            f"{name}: steps not strictly increasing ({steps[i]:.0f} then {steps[i + 1]:.0f}, "
            f"lines {i + 2} and {i + 3})"
        )
    if len(steps) and steps[-1] > total:
        return f"{name}: step {steps[-1]:.0f} passes total_timesteps {total}"
    return None


def refusal(run, allow_dirty=False):
    """Why `run` must not be used on its own merits, or None if it may. With allow_dirty, a
    provenance that records uncommitted changes is no reason (the sweep's --allow-dirty)."""
    if run.provenance is not None and not allow_dirty:
        if reason := provenance_refusal(run.provenance):
            return reason
    total = run.config.get("total_timesteps")
    if total is None:
        return "config.json has no total_timesteps"
    if not isinstance(total, int) or isinstance(total, bool):
        return f"config.json total_timesteps is {total!r}, not a whole number"
    for name, log in [("eval.csv", run.evals), ("progress.csv", run.progress)]:
        if reason := step_refusal(name, log["global_step"], total):
            return reason
    steps = run.evals["global_step"]
    if len(steps) == 0 or steps[-1] < total:
        reached = int(steps[-1]) if len(steps) else 0
        return f"incomplete: eval.csv reaches step {reached} of total_timesteps {total}"
    return None


def unusable(path, allow_dirty=False):
    """Why the run folder at `path` cannot be used, or None: the analysis's test of a run, and
    the sweep's test of a run being done."""
    try:
        return refusal(load_run(path), allow_dirty)
    except RunError as error:
        return str(error)


# ---------------------------------------------------------------- equivalent versions


@dataclass
class Equivalences:
    """Which recorded blobs are the same program: `same_as[file, blob]` is the older blob it is
    equivalent to; `added_flags[file, canonical blob]`, the flags the newer versions added, with
    the values that reproduce the older; `legacy_files[file]`, the blob that runs without a
    "files" record imported (LEGACY_IMPORTS)."""

    same_as: dict = field(default_factory=dict)
    added_flags: dict = field(default_factory=dict)
    legacy_files: dict = field(default_factory=dict)

    def canonical(self, name, blob):
        """The oldest blob that `blob` of file `name` is recorded as equivalent to."""
        while (name, blob) in self.same_as:
            blob = self.same_as[name, blob]
        return blob


def equivalence_entries(content):
    """The equivalence file's "equivalent" list, each entry checked for its keys."""
    entries = content.get("equivalent", [])
    for i, entry in enumerate(entries):
        missing = [key for key in ("file", "blob", "same_as") if key not in entry]
        if missing:
            raise EquivalenceError(f"entry {i} of 'equivalent' lacks {', '.join(missing)}")
    return entries


def read_equivalences(source=EQUIVALENCES):
    """Equivalences from an equivalence file: `source` is its path (a file that does not exist:
    no equivalences) or its content. The file, sweep/equivalent_versions.json, holds
    {"legacy_files": {file: blob, "checked": ...}, "equivalent": [{"file", "blob", "same_as",
    "added_flags": {flag: value}, "evidence", "checked"}, ...]}: each entry records that a newer
    blob of a file gives the same runs as an older one. Raises EquivalenceError for a file that
    cannot be read or used: an entry without its keys, a blob given two older ones, a cycle, two
    values for one added flag."""
    if not isinstance(source, dict):
        if not os.path.exists(source):
            return Equivalences()
        try:
            with open(source) as f:
                source = json.load(f)
        except (OSError, ValueError) as error:
            raise EquivalenceError(f"unreadable ({type(error).__name__}: {error})") from None
    try:
        return build_equivalences(source)
    except (AttributeError, TypeError) as error:
        raise EquivalenceError(f"not in the expected format ({error})") from None


def build_equivalences(content):
    """Equivalences from the equivalence file's content (see read_equivalences)."""
    legacy = {k: v for k, v in content.get("legacy_files", {}).items() if k != "checked"}
    equivalences = Equivalences(legacy_files=legacy)
    entries = equivalence_entries(content)
    for entry in entries:
        key = entry["file"], entry["blob"]
        if equivalences.same_as.get(key, entry["same_as"]) != entry["same_as"]:
            raise EquivalenceError(f"{key[0]} {key[1]} is recorded as the same as two blobs")
        equivalences.same_as[key] = entry["same_as"]
    for name, blob in list(equivalences.same_as):
        seen = {blob}
        while (name, blob) in equivalences.same_as:
            blob = equivalences.same_as[name, blob]
            if blob in seen:
                raise EquivalenceError(f"{name}: the versions recorded as the same form a cycle")
            seen.add(blob)
    for entry in entries:
        flags = equivalences.added_flags.setdefault(
            (entry["file"], equivalences.canonical(entry["file"], entry["blob"])), {}
        )
        for flag, value in entry.get("added_flags", {}).items():
            if flags.setdefault(flag, value) != value:
                raise EquivalenceError(f"{entry['file']}: two values for added flag {flag}")
    return equivalences


def recorded_files(run, equivalences):
    """{file: blob} of the project files the run imported, None without provenance. A
    provenance without "files" (the runs before it was recorded) names the script and the
    LEGACY_IMPORTS, with the equivalence file's legacy blobs (None where it has none)."""
    if run.provenance is None:
        return None
    if "files" in run.provenance:
        return dict(run.provenance["files"])
    files = {f"{run.script}.py": run.blob}
    for name in LEGACY_IMPORTS.get(run.script, ()):
        files[name] = equivalences.legacy_files.get(name)
    return files


def identify(run, equivalences):
    """Set run.files to its files' canonical blobs and run.flags to its flags, those that an
    equivalent newer version of its files added filled in where the run lacks them."""
    flags = {key: value for key, value in run.config.items() if key not in POOL_IGNORES}
    files = recorded_files(run, equivalences)
    if files is not None:
        files = {name: equivalences.canonical(name, blob) for name, blob in files.items()}
        for name, blob in files.items():
            for flag, value in equivalences.added_flags.get((name, blob), {}).items():
                flags.setdefault(flag, value)
    run.files, run.flags = files, flags


# ---------------------------------------------------------------- pooling


def pool_key(run):
    """Runs may be pooled when this is the same: the files' canonical text and the flags."""
    return json.dumps(run.files, sort_keys=True), json.dumps(run.flags, sort_keys=True)


def describe_difference(run, kept):
    """Why `run` differs from `kept`, the first run of the kept group."""
    if run.files is None:
        return "no provenance, and runs with provenance are used"
    names = sorted(set(run.files) | set(kept.files))
    changed = [name for name in names if run.files.get(name) != kept.files.get(name)]
    if changed:
        differences = [
            f"{name} {run.files.get(name) or 'unrecorded'} differs from "
            f"{kept.files.get(name) or 'unrecorded'}"
            for name in changed
        ]
        return "; ".join(differences) + " (not recorded as equivalent)"
    keys = set(run.flags) | set(kept.flags)
    different = sorted(k for k in keys if run.flags.get(k) != kept.flags.get(k))
    return "flags differ: " + ", ".join(f"{k}={run.flags.get(k)!r}" for k in different)


def choose_group(runs):
    """Split one (env_id, script)'s runs into pool groups; return (kept runs, refusals)."""
    groups = defaultdict(list)
    for run in runs:
        groups[pool_key(run)].append(run)
    kept = max(
        groups.values(),
        key=lambda g: (g[0].files is not None, len(g), max(r.unix_time for r in g)),
    )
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


def usable_runs(folders, equivalences=None, judge=refusal):
    """Load every run below `folders` and identify (`identify`, with `equivalences`:
    read_equivalences; None: no versions are equivalent) each that `judge(run)` accepts (it says
    why a run may not be used, or None). Returns ([runs], [(path, reason) for each refused run])."""
    equivalences = equivalences or Equivalences()
    paths, refused = find_run_dirs(folders)
    usable = []
    for path in paths:
        try:
            run = load_run(path)
        except RunError as error:
            refused.append((path, str(error)))
            continue
        reason = judge(run)
        if reason:
            refused.append((path, reason))
        else:
            identify(run, equivalences)
            usable.append(run)
    return usable, refused


def pool_by(runs, key):
    """Pool identified runs that share `key(run)` (a sortable value), each group by
    choose_group: returns ({key: [runs]}, [(path, reason) for each run left out]), in key order."""
    candidates = defaultdict(list)
    for run in runs:
        candidates[key(run)].append(run)
    pools, refused = {}, []
    for value, group in sorted(candidates.items()):
        pools[value], group_refusals = choose_group(group)
        refused += group_refusals
    return pools, refused


def pool_runs(folders, equivalences=None, judge=refusal):
    """Load and pool every run below `folders` (usable_runs), one pool per (env_id, script).

    Returns ({env_id: {script: [runs]}}, [(path, reason) for each refused run]).
    """
    runs, refused = usable_runs(folders, equivalences, judge)
    groups, group_refusals = pool_by(runs, lambda run: (run.env_id, run.script))
    pools = defaultdict(dict)
    for (env_id, script), pooled in groups.items():
        pools[env_id][script] = pooled
    return dict(pools), refused + group_refusals
