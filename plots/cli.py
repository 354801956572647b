"""The command-line conventions of the tools (the analysis, the sweep, the equivalence check):
one error line, one seed syntax, one report scaffold.

- `fail`: bad input is one line on stderr, `PROG: error: MESSAGE`, and exit code 2 (a failure
  while writing: exit code 1), as argparse and the training scripts do; `Parser` sends
  argparse's own errors through it.
- `parse_seeds`: `1-10`, `1 2 5`, `1-3 7`, in order; at most MAX_SEEDS.
- `report_parser`, `check_report`, `usable`, `make_out`, `written`, `write_text`,
  `skip_lines`: what every report command shares: run folders as arguments, `--out`, `--reps`,
  `--seed`; outputs written whole or not at all (a `.part` file renamed when whole); the
  refused runs on stderr.
"""

import argparse
import os
import re
import shlex
import sys

from plots.run_folders import (
    EQUIVALENCES,
    EquivalenceError,
    find_run_dirs,
    read_equivalences,
    refusal,
    usable_runs,
)

PROG = "plots"  # the command's name in its error lines: set by each command's entry point
MAX_SEEDS = 10_000  # a longer list of seeds is a typo, not a sweep
MAX_SEED = 2**32 - 1  # numpy's and gymnasium's seeds are 32-bit


def fail(message, code=2):
    """One line on stderr and the exit code: 2 for bad input, 1 for a failure while working."""
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(code)


class Parser(argparse.ArgumentParser):
    """argparse with the error line of `fail` (argparse would print the whole usage first)."""

    def __init__(self, **kwargs):
        super().__init__(prog=PROG, **kwargs)

    def error(self, message):
        fail(message)


def parse_seeds(tokens, option="--seeds"):
    """[1, 2, 3, 7] from ["1-3", "7"], in the order given (a seed given twice is there twice).
    Bad input (a token that is neither a seed nor a range, a seed past MAX_SEED, more than
    MAX_SEEDS seeds) fails with one line."""
    seeds = []
    for token in tokens:
        match = re.fullmatch(r"(\d+)(?:-(\d+))?", token)
        first, last = (int(match[1]), int(match[2] or match[1])) if match else (0, -1)
        if last < first:
            fail(f"{option}: {token!r} is neither a seed nor a range like 1-10")
        if last > MAX_SEED:
            fail(f"{option}: {token!r}: seeds go from 0 to {MAX_SEED}")
        if len(seeds) + last - first + 1 > MAX_SEEDS:
            fail(f"{option}: {' '.join(tokens)} names more than {MAX_SEEDS:,} seeds")
        seeds += range(first, last + 1)
    return list(seeds)


def report_parser(description, outputs):
    """The parser of a report command: run folders, --out (the default: `_analysis` inside the
    first folder, never scanned for runs), --reps and --seed of the bootstrap."""
    parser = Parser(description=description)
    parser.add_argument("folders", nargs="+", help="folders that hold run folders, at any depth")
    parser.add_argument(
        "--out", help=f"folder for {outputs} (default: _analysis in the first folder)"
    )
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples per interval")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resamples")
    return parser


def check_report(args):
    """The checks every report command makes before it reads a run: the folders exist, --reps
    is at least 1, --out is a folder that can be written (made if need be)."""
    missing = [folder for folder in args.folders if not os.path.isdir(folder)]
    if missing:
        fail(f"no such folder: {missing[0]}")
    if args.reps < 1:
        fail(f"--reps must be at least 1, got {args.reps}")
    args.out = args.out or os.path.join(args.folders[0], "_analysis")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        fail(f"--out {args.out} is a file, not a folder")


def make_out(out):
    """Make the output folder, or fail with one line (exit 2: where to write is bad input)."""
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as error:
        fail(f"--out {out}: {error.strerror}")
    if not os.access(out, os.W_OK):
        fail(f"--out {out}: not writable")


def written(path, write):
    """Call write(part) to write the file `path.part`, then rename it to `path`: never a
    half-written output. A failure (a full disk) is one line and exit code 1."""
    part = path + ".part"
    try:
        write(part)
        os.replace(part, path)
    except OSError as error:
        if os.path.exists(part):
            os.remove(part)
        fail(f"cannot write {path}: {error.strerror or error}", code=1)
    print(f"wrote {path}")


def write_text(path, text):
    """A text output, written whole (see `written`)."""

    def write(part):
        with open(part, "w") as f:
            f.write(text)

    written(path, write)


def equivalences():
    """The equivalence file's record of which versions give the same runs; fails with one line
    where it cannot be used."""
    try:
        return read_equivalences(EQUIVALENCES)
    except EquivalenceError as error:
        fail(f"{os.path.relpath(EQUIVALENCES)}: {error}")


def usable(folders, judge=refusal):
    """(usable runs, refused runs) below `folders` (run_folders.usable_runs, with the
    equivalence file), every refused and skipped folder named on stderr. Fails with one line
    where there is no run folder, or no run is usable."""
    if not find_run_dirs(folders)[0]:
        fail(f"no run folders (env__script__seed__time/config.json) below {' '.join(folders)}")
    runs, refused = usable_runs(folders, equivalences(), judge)
    skip_lines(refused)
    if not runs:
        fail(f"all {len(refused)} run folders were refused (reasons above)")
    return runs, refused


def add_env_ids(parser):
    """The --env-ids option of a report command."""
    parser.add_argument("--env-ids", nargs="+", help="the tasks to use (default: all)")


def of_env_ids(runs, env_ids):
    """The runs of the tasks `env_ids` (all of them for None). Fails with one line where one of
    the tasks has no usable run."""
    tasks = sorted({run.env_id for run in runs})
    absent = [env_id for env_id in env_ids or [] if env_id not in tasks]
    if absent:
        fail(f"--env-ids {absent[0]}: no usable runs (tasks: {', '.join(tasks)})")
    return [run for run in runs if env_ids is None or run.env_id in env_ids]


def skip_lines(refused):
    """The refused runs on stderr, one line each with the reason."""
    for path, reason in refused:
        print(f"skip {path}: {reason}", file=sys.stderr)


def command_line(name, argv):
    """How a command was run, for the "Made by" line of its outputs."""
    return shlex.join(["python", "-m", "plots", name, *map(str, argv)])
