"""Show that a changed script still makes the same runs as before, and record it for the analysis.

    python -m sweep.equivalence OLD_COMMIT              # the scripts as they are now against OLD
    python -m sweep.equivalence OLD_COMMIT --new NEW    # two commits

A run reproduces on one machine with the same package versions only (another CPU rounds
differently), so equivalence is shown by running both texts of each script side by side, here,
with the same flags, and comparing what they log: every cell of progress.csv but the speed
(`sps`), every cell of eval.csv and replay_counts.csv, as text. Each text runs beside the
`sumtree.py` of its own commit. The scripts' defaults are what is compared: a flag the new text
adds must keep its old behaviour at its default.

When every log is identical, the evidence goes to sweep/equivalence/<new blob>.json and an entry
into sweep/equivalent_versions.json, which the analysis reads: it pools the runs of the new blob
with those of the old one, and no other versions. A difference is printed, nothing is recorded,
and the exit code is 1; bad input exits with 2.
"""

import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from plots import cli
from plots.provenance import ROOT, SCRIPTS, GitMissing, blob_of, git, git_output, machine

RECORD = ROOT / "sweep" / "equivalent_versions.json"
EVIDENCE = ROOT / "sweep" / "equivalence"
SHARED = ["sumtree.py"]  # imported by the scripts; each text runs beside its own commit's
# Short runs that pass through every part of the loop: episodes that end both ways, updates
# from step 640 on, priorities, evaluations.
CHECKS = [("InvertedPendulum-v5", 5000), ("Hopper-v5", 5000)]
ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}


def text_of(rev, name):
    """A file's text at a commit, or in the working tree (rev None)."""
    if rev is None:
        return (ROOT / name).read_text()
    proc = git(ROOT, "show", f"{rev}:{name}")
    if proc.returncode:
        cli.fail(f"{rev} has no {name}")
    return proc.stdout


def place(folder, rev, script):
    """Write the script and the shared files of one version into folder."""
    folder.mkdir(parents=True)
    for name in [f"{script}.py", *SHARED]:
        (folder / name).write_text(text_of(rev, name))


def launch(folder, script, env_id, steps):
    """Start one run of the script in folder; its run folder goes to folder/runs."""
    command = [
        sys.executable,
        f"{script}.py",
        "--env-id",
        env_id,
        "--seed",
        "1",
        "--total-timesteps",
        str(steps),
        "--eval-every",
        "1000",
        "--threads",
        "1",
    ]
    log = open(folder / "log.txt", "w")
    return subprocess.Popen(
        command, cwd=folder, stdout=log, stderr=subprocess.STDOUT, env=os.environ | ENV
    ), command


def logs(folder):
    """{file: rows as lists of text cells} of the run in folder/runs, sps dropped (the one place
    outside run_folders that reads a run's files: it compares their text, cell by cell)."""
    (run,) = (folder / "runs").iterdir()
    tables = {}
    for name in ["progress.csv", "eval.csv", "replay_counts.csv"]:
        with open(run / name, newline="") as f:
            rows = list(csv.DictReader(f))
        tables[name] = [[v for k, v in row.items() if k != "sps"] for row in rows]
    return tables, json.loads((run / "config.json").read_text())


def first_difference(old, new):
    """Where two runs' logs first differ, or None."""
    for name in old:
        for i, (a, b) in enumerate(zip(old[name], new[name])):
            if a != b:
                return f"{name} row {i + 1}: {a} against {b}"
        if len(old[name]) != len(new[name]):
            return f"{name}: {len(old[name])} rows against {len(new[name])}"
    return None


def compare(script, old_rev, new_rev, scratch):
    """Run both texts of the script on each check; the evidence, or exit 1 on a difference."""
    checks = []
    for env_id, steps in CHECKS:
        folders = [scratch / script / env_id / side for side in ("old", "new")]
        for folder, rev in zip(folders, [old_rev, new_rev]):
            place(folder, rev, script)
        procs = [launch(folder, script, env_id, steps) for folder in folders]  # side by side
        for (proc, command), folder in zip(procs, folders):
            if proc.wait():
                cli.fail(f"{' '.join(command)} failed in {folder}; see log.txt", code=1)
        (old, old_config), (new, new_config) = (logs(folder) for folder in folders)
        if difference := first_difference(old, new):
            print(f"{script} on {env_id}: the logs differ at {difference}")
            sys.exit(1)
        rows = {name: len(table) for name, table in new.items()}
        print(f"{script} on {env_id}, {steps} steps: identical ({rows})")
        checks.append(
            {
                "env_id": env_id,
                "steps": steps,
                "command": " ".join(procs[0][1][1:]),
                "rows_compared": rows,
            }
        )
    added = {key: value for key, value in new_config.items() if key not in old_config}
    return checks, added


def record(script, old_rev, new_rev, checks, added):
    """Write the evidence file and the entry of sweep/equivalent_versions.json."""
    name = f"{script}.py"
    old_blob, new_blob = blob_of(text_of(old_rev, name)), blob_of(text_of(new_rev, name))

    evidence = {
        "file": name,
        "blob": new_blob,
        "same_as": old_blob,
        "old": git_output("rev-parse", old_rev),
        "new": git_output("rev-parse", new_rev) if new_rev else "working tree",
        "shared_files": {
            f: [blob_of(text_of(old_rev, f)), blob_of(text_of(new_rev, f))] for f in SHARED
        },
        "compared": "every cell of progress.csv but sps, of eval.csv and of replay_counts.csv",
        "checks": checks,
        "added_flags": added,
    } | machine()
    EVIDENCE.mkdir(exist_ok=True)
    path = EVIDENCE / f"{new_blob}.json"
    path.write_text(json.dumps(evidence, indent=2) + "\n")
    entries = json.loads(RECORD.read_text()) if RECORD.exists() else {"equivalent": []}
    entry = {
        "file": name,
        "blob": new_blob,
        "same_as": old_blob,
        "added_flags": added,
        "evidence": str(path.relative_to(ROOT)),
        "checked": f"identical logs side by side on {evidence['cpu']}: "
        + ", ".join(f"{c['env_id']} {c['steps']} steps" for c in checks),
    }
    kept = [e for e in entries["equivalent"] if e["blob"] != new_blob]
    entries["equivalent"] = kept + [entry]
    RECORD.write_text(json.dumps(entries, indent=2) + "\n")
    print(f"recorded: {name} {new_blob} makes the runs of {old_blob} ({path.relative_to(ROOT)})")


def main():
    cli.PROG = "sweep.equivalence"
    parser = cli.Parser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", help="the commit whose scripts made the runs")
    parser.add_argument("--new", help="a commit (default: the scripts as they are now)")
    parser.add_argument("--scripts", nargs="+", choices=SCRIPTS, default=SCRIPTS)
    args = parser.parse_args()
    try:
        for rev in [args.old, args.new]:
            if rev is not None and git_output("rev-parse", "--verify", f"{rev}^{{commit}}") is None:
                cli.fail(f"{rev} is not a commit")
        with tempfile.TemporaryDirectory() as scratch:
            for script in args.scripts:
                name = f"{script}.py"
                if blob_of(text_of(args.old, name)) == blob_of(text_of(args.new, name)):
                    print(f"{name}: the same text in both: nothing to show")
                    continue
                checks, added = compare(script, args.old, args.new, Path(scratch))
                record(script, args.old, args.new, checks, added)
    except GitMissing as error:
        cli.fail(str(error))
    except OSError as error:
        cli.fail(f"cannot write: {error.strerror or error}", code=1)


if __name__ == "__main__":
    main()
