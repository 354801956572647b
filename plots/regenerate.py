"""Every results file from the committed inputs: one command per study, as listed in STUDIES.

    python -m plots all             # rewrite results/ (a few minutes; corners: much longer)
    python -m plots all --check     # write into a temporary folder, compare with results/

A study's name gives its inputs (sweep/<study>/, or the folders listed), its command and its
output folder results/<study>/. With --check nothing under results/ is written: each command
writes into a temporary copy of the layout, and every file it writes is compared with the
committed one, byte for byte, apart from the "Made by `...`" command of a table (it names the
output folder). It lists every file that differs or is missing and exits 1 if any does.
`--only STUDY ...` runs some of the studies. The files under results/ that no command makes (the
benchmarks' timings in results/speed/, the printed tables of the first learning check) are
records, not outputs: they are never rewritten.
"""

import difflib
import glob
import os
import re
import subprocess
import sys
import tempfile
import time

from plots import cli
from plots.provenance import ROOT

# (study, command and its arguments, the output folder's place in them as {out}). The inputs
# are relative to the repository; the run folders are committed.
FIELD_RUNS = [f"sweep/field/{name}" for name in ("Hopper-v5__*", "Walker2d-v5__*")]
# fmt: off
STUDIES = [
    ("paper", ["analyze", "sweep/paper", "--out", "{out}"]),
    ("field", ["analyze", "sweep/field", "--out", "{out}"]),
    ("field", ["anchor", "sweep/field", "--out", "{out}"]),
    ("field", ["corner-policy", *FIELD_RUNS, "--workers", "2", "--out", "{out}/corners.md"]),
    ("cause", ["anchor", "sweep/field", "sweep/field_probes", "sweep/cause", "--base",
               "sweep/field", "--steps", "50000", "75000", "100000", "--out", "{out}"]),
    ("no_l2", ["sensitivity", "sweep/paper", "sweep/no_l2", "--out", "{out}", "--seeds", "1-5",
               "--env-ids", "HalfCheetah-v5"]),
    ("sensitivity", ["sensitivity", "sweep/paper", "sweep/sensitivity", "--out", "{out}",
                     "--seeds", "1-5"]),
    ("ten_seeds", ["analyze", "sweep/paper", "sweep/seeds_6-10", "--env-ids", "Hopper-v5",
                   "Walker2d-v5", "--out", "{out}"]),
    ("walker2d_1m", ["analyze", "sweep/walker2d_1m", "--out", "{out}"]),
    ("replication", ["analyze", "sweep/replication", "--out", "{out}"]),
    ("replication", ["sensitivity", "sweep/paper", "sweep/sensitivity", "sweep/replication",
                     "--out", "{out}/seeds_1-10", "--seeds", "1-10"]),
    ("learning_check", ["analyze", "sweep/learning_check", "--out", "{out}"]),
    ("quick_example", ["analyze", "sweep/quick_example", "--out", "{out}"]),
    ("preset_power", ["preset-power", "sweep/paper", "--env-ids", "InvertedPendulum-v5",
                      "InvertedDoublePendulum-v5", "--steps", "25000", "50000", "--out", "{out}"]),
    ("per_sampling", ["per-sampling", "--out", "{out}"]),
    ("bootstrap_coverage", ["bootstrap-coverage", "--out", "{out}"]),
]
# fmt: on
MADE_BY = re.compile(r"(Made|Written) by `[^`]*`")


def expand(words, out):
    """The command's words with {out} filled in and the run-folder patterns expanded, in order."""
    expanded = []
    for word in words:
        word = word.replace("{out}", out)
        matches = sorted(glob.glob(word, root_dir=ROOT)) if "*" in word else [word]
        expanded += [m + "/" if "*" in word else m for m in matches]
    return expanded


def run(study, words, out):
    """Run one command of a study from the repository root; its output lines are kept."""
    command = [sys.executable, "-m", "plots", *expand(words, out)]
    print(f"{study}: {cli.command_line(words[0], expand(words[1:], out))}", flush=True)
    env = os.environ | {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    proc = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode:
        print(proc.stderr, file=sys.stderr, end="")
        cli.fail(f"{study}: {words[0]} exited with code {proc.returncode}", code=1)
    return [line.split(" ", 1)[1] for line in proc.stdout.splitlines() if line.startswith("wrote ")]


def same(made, committed):
    """Whether two output files agree, a table's "Made by" command apart."""
    if not os.path.exists(committed):
        return False
    with open(made, "rb") as a, open(committed, "rb") as b:
        new, old = a.read(), b.read()
    if made.endswith(".md"):
        new, old = (MADE_BY.sub("Made by", text.decode()) for text in (new, old))
    return new == old


def difference(made, committed):
    """The first lines where a table differs from the committed one."""
    if not made.endswith(".md") or not os.path.exists(committed):
        return ""
    with open(made) as a, open(committed) as b:
        new, old = (MADE_BY.sub("Made by", f.read()).splitlines() for f in (a, b))
    lines = list(difflib.unified_diff(old, new, "committed", "made", n=0, lineterm=""))
    return "\n".join("    " + line[:160] for line in lines[2:8])


def main(argv):
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with results/, write none")
    parser.add_argument("--only", nargs="+", metavar="STUDY", help="run these studies only")
    args = parser.parse_args(argv)
    names = list(dict.fromkeys(study for study, _ in STUDIES))
    unknown = [name for name in args.only or [] if name not in names]
    if unknown:
        cli.fail(f"--only {unknown[0]}: no such study (studies: {', '.join(names)})")
    chosen = [(study, words) for study, words in STUDIES if study in (args.only or names)]
    start, differing = time.time(), []
    # The scratch folder sits in the repository, two levels above its outputs as results/ is,
    # so that the links a table makes to the repository's files read the same.
    with tempfile.TemporaryDirectory(prefix=".results-check-", dir=ROOT) as scratch:
        for study, words in chosen:
            committed = os.path.join("results", study)
            out = os.path.join(scratch, study) if args.check else committed
            for path in run(study, words, out):
                if not args.check:
                    continue
                relative = os.path.relpath(path, scratch)
                committed_path = os.path.join(ROOT, "results", relative)
                if not same(path, committed_path):
                    differing.append(relative)
                    print(f"differs: results/{relative}\n{difference(path, committed_path)}")
    print(f"{len(chosen)} commands in {time.time() - start:.0f} s", end="")
    if args.check:
        print(f"; {len(differing)} files differ from results/" if differing else "; all equal")
        sys.exit(1 if differing else 0)
    print()
