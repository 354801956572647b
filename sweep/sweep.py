"""Sweep runner: the training scripts over a grid of scripts x env ids x seeds, resumable.

    python sweep/sweep.py --env-ids Hopper-v5 --seeds 1-5 --total-timesteps 300000 \\
        -- --eval-every 5000                    # the flags after -- go to every script as they are
    python sweep/sweep.py --preset paper --workers 2 --commit    # the paper's grid: 105 runs
    python sweep/sweep.py --preset paper --print-commands > commands.txt    # GNU parallel, sbatch
    python sweep/sweep.py --preset paper --submitit --partition cpu          # Slurm via submitit

`--help` lists the options; sweep/README.md explains them with examples.

Each run is a subprocess of its script with one thread (`--threads 1`, OMP_NUM_THREADS=1,
MKL_NUM_THREADS=1) and MUJOCO_GL=egl, `--workers` of them at a time. The runs go seed by seed,
within a seed task by task and script by script, so that a sweep stopped halfway holds comparable
data for every variant; the preset runs its short pendulum tasks first.

A run is identified by its script and the flags the sweep passes to it: env id, seed, total steps,
the flags after --, and --threads 1. It runs in DIR/_running/<run>/, its log beside its run folder.
Once it has written its final evaluation, the runner adds "provenance" to its config.json (the git
commit, the script's blob hash and whether that differs from the commit's, all taken at launch,
and the flags) and moves the run folder into DIR, with the log inside. So DIR holds finished runs
only. A sweep started again skips the runs it finds finished in DIR and starts every other run from
scratch, after removing what earlier attempts at it left in DIR and in DIR/_running/. A failed run
is reported at once and the sweep goes on; the exit code is 1 if any run failed, 2 on bad input.
With --hours H, a run starts only if the speed of the finished runs in DIR says it will end
within H hours: a run cut short starts again from scratch, so its time would be lost.
"""

import argparse
import csv
import dataclasses
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import submitit
from tqdm import tqdm

ROOT = Path(__file__).resolve().parent.parent  # the repository: the scripts live here
SWEEP = Path(__file__).resolve()
SCRIPTS = ["ddpg_uniform", "ddpg_per_proportional", "ddpg_per_rank"]
RESERVED = ["env_id", "seed", "total_timesteps", "threads", "runs_dir"]  # flags the sweep sets
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
RUNNING = "_running"  # DIR/_running/<run>/: a run in progress, its log beside its run folder
LOG = "sweep.log"  # the script's stdout and stderr
PAPER = [  # (env ids, seeds, total steps, pass-through flags): Hou et al.'s tasks (issue 11)
    (["InvertedPendulum-v5", "InvertedDoublePendulum-v5"], range(1, 11), 50_000, ["--eval-every", "1000"]),
    (["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"], range(1, 6), 300_000, ["--eval-every", "5000"]),
]  # fmt: skip


@dataclass(frozen=True)
class Run:
    script: str
    env_id: str
    seed: int
    total_timesteps: int
    extra: tuple = ()  # flags passed through to the script

    @property
    def name(self):
        """The start of the script's run folder name: {env_id}__{script}__{seed}."""
        return f"{self.env_id}__{self.script}__{self.seed}"

    @property
    def args(self):
        """The script's flags that identify the run: all but --runs-dir."""
        run = ["--env-id", self.env_id, "--seed", str(self.seed)]
        steps = ["--total-timesteps", str(self.total_timesteps)]
        return run + steps + list(self.extra) + ["--threads", "1"]

    @property
    def key(self):
        """The name of the run's folder under DIR/_running/: its name and a hash of its flags."""
        return f"{self.name}__{hashlib.sha1(json.dumps(self.args).encode()).hexdigest()[:10]}"


@dataclass
class Result:
    run: Run
    command: str
    log: Path
    folder: Path | None = None  # the finished run folder in DIR
    error: str | None = None  # None: the run finished


# ---------------------------------------------------------------------------------- the grid


def expand(scripts, env_ids, seeds, total_timesteps, extra):
    """The runs of a grid, seed by seed, then task by task, then script by script."""
    return [
        Run(script, env_id, seed, total_timesteps, tuple(extra))
        for seed in seeds
        for env_id in env_ids
        for script in scripts
    ]


def paper_runs():
    """The paper reproduction: each group of tasks in turn, the short pendulum tasks first."""
    return [run for group in PAPER for run in expand(SCRIPTS, *group)]


def parse_seeds(tokens):
    """[1, 2, 3, 7] from ["1-3", "7"]."""
    seeds = []
    for token in tokens:
        match = re.fullmatch(r"(\d+)(?:-(\d+))?", token)
        if not match or (match[2] and int(match[2]) < int(match[1])):
            bad_input(f"--seeds: {token!r} is neither a seed nor a range like 1-10")
        seeds += range(int(match[1]), int(match[2] or match[1]) + 1)
    return seeds


def flag_values(args):
    """{config key: value as text} of script flags: --eval-every 100 or --eval-every=100 gives
    {"eval_every": "100"}, a bare --save-model "true", --no-save-model {"save_model": "false"}."""
    values, i = {}, 0
    while i < len(args):
        if not args[i].startswith("--"):
            raise ValueError(f"expected a flag, got {args[i]!r}")
        name, value = args[i][2:], None
        if "=" in name:
            name, value = name.split("=", 1)
        elif i + 1 < len(args) and not args[i + 1].startswith("--"):
            value, i = args[i + 1], i + 1
        elif name.startswith("no-"):
            name, value = name[3:], "false"
        else:
            value = "true"
        values[name.replace("-", "_")] = value
        i += 1
    return values


# ------------------------------------------------------------------------ the command line


def bad_input(message):
    """One line on stderr and exit code 2, like the scripts."""
    print(f"sweep.py: error: {message}", file=sys.stderr)
    sys.exit(2)


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print the whole usage first
        bad_input(message)


def parse_args(argv):
    """The options and the runs they ask for; exits with code 2 on bad input."""
    cut = argv.index("--") if "--" in argv else len(argv)
    own, extra = argv[:cut], argv[cut + 1 :]
    parser = ArgumentParser(description=__doc__.split("\n\n")[0], epilog="See sweep/README.md.")
    add = parser.add_argument
    # fmt: off
    add("--preset", choices=["paper"], help="the paper's grid (issue 11) instead of the next four")
    add("--scripts", nargs="+", choices=SCRIPTS, metavar="SCRIPT",
        help="of ddpg_uniform, ddpg_per_proportional, ddpg_per_rank (default: all three)")
    add("--env-ids", nargs="+", metavar="ENV_ID", help="Gymnasium ids")
    add("--seeds", nargs="+", help="seeds and ranges: 1-10, or 1 2 5, or 1-3 7")
    add("--total-timesteps", type=int, metavar="N", help="the steps of every run")
    add("--out", type=Path, default=ROOT / "sweep" / "runs", metavar="DIR",
        help="where the run folders go (default: sweep/runs/)")
    add("--workers", type=int, default=os.cpu_count(), metavar="N",
        help="runs at a time (default: the number of cores)")
    add("--commit", action="store_true", help="git-commit each finished run's json and csv files")
    add("--hours", type=float, metavar="H",
        help="start only the runs expected to end within H hours, by the finished runs' speed")
    add("--print-commands", action="store_true", help="print one command per run, run nothing")
    add("--submitit", action="store_true", help="submit the runs as a job array through submitit")
    add("--cluster", choices=["slurm", "local"], default="slurm",
        help="submitit's executor; local runs the jobs on this machine (default: slurm)")
    add("--partition", help="the Slurm partition")
    add("--timeout-min", type=int, default=720, metavar="N",
        help="each Slurm job's time limit in minutes (default: 720)")
    # fmt: on
    args = parser.parse_args(own)
    args.out = args.out.resolve()
    grid = [args.scripts, args.env_ids, args.seeds, args.total_timesteps]
    if args.preset and (any(option is not None for option in grid) or extra):
        bad_input("--preset sets the whole grid: drop --scripts, --env-ids, --seeds, "
                  "--total-timesteps and the flags after --")  # fmt: skip
    if not args.preset and None in grid[1:]:
        bad_input("give --env-ids, --seeds and --total-timesteps, or --preset paper")
    if args.workers < 1 or args.timeout_min < 1:
        bad_input("--workers and --timeout-min must be >= 1")
    if args.hours is not None and not args.hours > 0:  # not > 0: NaN too
        bad_input("--hours must be > 0")
    if args.hours is not None and (args.submitit or args.print_commands):
        bad_input("--hours is for the runs made here, not with --submitit or --print-commands")
    if args.preset:
        return args, paper_runs()
    if args.total_timesteps < 1:
        bad_input("--total-timesteps must be >= 1")
    for env_id in args.env_ids:  # an id with a module ("module:Env-v0") registers on import
        if ":" not in env_id and env_id not in gym.registry:
            bad_input(f"--env-ids: {env_id} is not a registered Gymnasium environment")
    try:
        given = flag_values(extra)
    except ValueError as error:
        bad_input(f"the flags after --: {error}")
    for name in RESERVED:
        if name in given:
            bad_input(f"--{name.replace('_', '-')} is set by the sweep, not after --")
    scripts = args.scripts or SCRIPTS
    runs = expand(scripts, args.env_ids, parse_seeds(args.seeds), args.total_timesteps, extra)
    if len(set(runs)) < len(runs):
        bad_input("the grid names a run twice (a script, env id or seed given twice)")
    return args, runs


def one_run_command(run, args):
    """The shell command that runs just this run through the sweep runner (resume and all)."""
    command = [sys.executable, str(SWEEP), "--out", str(args.out), "--scripts", run.script]
    command += ["--env-ids", run.env_id, "--seeds", str(run.seed)]
    command += ["--total-timesteps", str(run.total_timesteps)]
    command += ["--commit"] if args.commit else []
    return shlex.join(command + (["--", *run.extra] if run.extra else []))


# ------------------------------------------------------------------- the runs on disk


def read_config(folder):
    """The run's config.json, or None."""
    try:
        return json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return None


def same_run(config, run):
    """Whether a run's config.json is this run's: the sweep passed it the same flags, and
    config.json holds the values asked for (so --eval-every=100 matches --eval-every 100)."""
    recorded = config.get("provenance", {}).get("args")
    wanted = flag_values(run.args)
    if recorded is None or flag_values(recorded).keys() != wanted.keys():
        return False
    return all(same_value(config.get(key), text) for key, text in wanted.items())


def same_value(value, text):
    """Whether a value of config.json is the value that text gives on the command line."""
    if isinstance(value, bool):  # before int: True is an int too
        return text == str(value).lower()
    try:
        return type(value)(text) == value
    except (TypeError, ValueError):
        return False


def finished(folder):
    """Whether the run folder's eval.csv has reached the run's last step."""
    config = read_config(folder)
    try:
        with open(folder / "eval.csv") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return False
    return bool(config and rows) and int(rows[-1]["global_step"]) == config["total_timesteps"]


def attempts(out, run):
    """The run folders in out that belong to this run, finished or not."""
    if not out.is_dir():
        return []
    folders = [
        folder for folder in sorted(out.iterdir()) if folder.name.startswith(run.name + "__")
    ]
    return [folder for folder in folders if same_run(read_config(folder) or {}, run)]


def done_folder(out, run):
    """The finished run folder of this run in out, or None."""
    return next((folder for folder in attempts(out, run) if finished(folder)), None)


def last_sps(folder):
    """A run's steps per second from its start to its last episode (the scripts log it in
    progress.csv, evaluations included), or None."""
    try:
        with open(folder / "progress.csv") as f:
            rows = list(csv.DictReader(f))
        return float(rows[-1]["sps"])
    except (OSError, IndexError, KeyError, ValueError):
        return None


def expected_seconds(run, out):
    """How long the run will take, at the speed of the slowest finished run in out of the same
    env id (of any env id if there is none); None with no finished run to go by."""
    speeds = {}  # env id: the steps per second of its finished runs
    for folder in out.iterdir() if out.is_dir() else []:
        config = read_config(folder)
        if config and "provenance" in config and finished(folder) and (sps := last_sps(folder)):
            speeds.setdefault(config["env_id"], []).append(sps)
    pool = speeds.get(run.env_id) or [sps for env in speeds.values() for sps in env]
    return run.total_timesteps / min(pool) if pool else None


# ------------------------------------------------------------------------------ git


def git(cwd, *args):
    """git in cwd, retried while another process holds the index lock (others commit here too)."""
    for attempt in range(10):
        proc = subprocess.run(["git", "-C", str(cwd), *args], capture_output=True, text=True)
        if "index.lock" not in proc.stderr:
            break
        time.sleep(0.5 * (attempt + 1))
    return proc


def git_output(*args):
    """The output of a git command in the repository, or None if it failed."""
    proc = git(ROOT, *args)
    return proc.stdout.strip() if proc.returncode == 0 else None


def script_version(script):
    """Which text of the script a run about to start reads: the commit, the file's blob hash,
    and whether that blob differs from the commit's (uncommitted changes, or not committed)."""
    blob = git_output("hash-object", f"{script}.py")
    committed = git_output("rev-parse", f"HEAD:./{script}.py")
    return {"git_commit": git_output("rev-parse", "HEAD"), "script_blob": blob,
            "script_dirty": blob is None or blob != committed}  # fmt: skip


def commit_run(folder):
    """Commit the run's config.json and csv files (never model files): None, or git's error."""
    paths = [str(path) for path in sorted(folder.iterdir()) if path.suffix in (".json", ".csv")]
    status = git(folder, "status", "--porcelain", "--ignored", "--", *paths)
    if status.returncode == 0 and not status.stdout:
        return None  # committed already
    # The pathspec after -- commits these files only: what others have staged stays out.
    for args in (["add", "--"], ["commit", "-q", "-m", f"sweep: {folder.name}", "--"]):
        proc = git(folder, *args, *paths)
        if proc.returncode:
            return f"git {args[0]} failed: {(proc.stderr or proc.stdout).strip()}"
    return None


# ------------------------------------------------------------------------- one run


@dataclass
class Launch:
    run: Run
    command: list
    staging: Path  # DIR/_running/<run key>/
    provenance: dict
    proc: subprocess.Popen


def start(run, out):
    """Start a run that is not done, after removing every unfinished attempt at it."""
    for folder in attempts(out, run):
        if not finished(folder):
            shutil.rmtree(folder)
    staging = out / RUNNING / run.key
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    script = str(ROOT / f"{run.script}.py")
    command = [sys.executable, script, *run.args, "--runs-dir", str(staging)]
    provenance = script_version(run.script) | {"args": run.args}  # the text about to be read
    with open(staging / LOG, "w") as log:
        env = os.environ | THREAD_ENV
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    return Launch(run, command, staging, provenance, proc)


def finish(launch, commit):
    """Wait for a run; if it finished, record its provenance and move it into DIR."""
    code = launch.proc.wait()
    result = Result(launch.run, shlex.join(launch.command), launch.staging / LOG)
    folders = [path for path in launch.staging.iterdir() if path.is_dir()]
    if code != 0 or len(folders) != 1:
        error = f"exit code {code}" if code else f"{len(folders)} run folders, not 1"
        return dataclasses.replace(result, error=error)
    folder, out = folders[0], launch.staging.parent.parent
    config = read_config(folder)
    config["runs_dir"] = str(out)  # where the folder is about to move
    config["provenance"] = launch.provenance
    if not (same_run(config, launch.run) and finished(folder)):
        error = "no final evaluation, or config.json lacks a flag as given (abbreviated?)"
        return dataclasses.replace(result, error=error)
    # Only finished runs get provenance, so that no analysis pools a run left in _running/.
    (folder / "config.json").write_text(json.dumps(config, indent=2))
    os.replace(launch.staging / LOG, folder / LOG)
    final = out / folder.name
    folder.rename(final)
    launch.staging.rmdir()
    error = commit_run(final) if commit else None
    return dataclasses.replace(result, log=final / LOG, folder=final, error=error)


def run_one(run, out, commit):
    """One run from start to end: what a submitit job does."""
    return finish(start(run, out), commit)


# -------------------------------------------------------------------- many runs


def run_local(runs, out, workers, commit, report, deadline=None, note=print):
    """Run the runs here, `workers` at a time, reporting each result as it comes. With a
    deadline (a time.time()), a run expected to end after it is not started: the runs not
    started are returned."""
    queue, running, later = list(runs), [], []
    try:
        while queue or running:
            while queue and len(running) < workers:
                run = queue.pop(0)
                seconds = expected_seconds(run, out) if deadline else None  # None: it starts
                if seconds and time.time() + seconds > deadline:
                    if not later:  # the others that do not fit are counted in the summary
                        left = max(deadline - time.time(), 0)
                        note(f"not started: {run.name}: about {seconds / 60:.0f} min, "
                             f"{left / 60:.0f} min left; the summary counts any others")  # fmt: skip
                    later.append(run)
                else:
                    running.append(start(run, out))
            time.sleep(0.2)
            for launch in [launch for launch in running if launch.proc.poll() is not None]:
                running.remove(launch)
                report(finish(launch, commit))
    finally:
        for launch in running:  # interrupted: leave no run going on without its runner
            launch.proc.terminate()
    return later


def run_submitit(runs, args, report):
    """Submit the runs as one job array through submitit and report each result as it comes."""
    executor = submitit.AutoExecutor(folder=args.out / "_submitit", cluster=args.cluster)
    slurm = {"slurm_partition": args.partition} if args.partition else {}
    executor.update_parameters(
        name="ddpg-sweep",
        timeout_min=args.timeout_min,
        cpus_per_task=1,
        slurm_array_parallelism=args.workers,
        **slurm,
    )
    n = len(runs)
    pending = list(zip(executor.map_array(run_one, runs, [args.out] * n, [args.commit] * n), runs))
    while pending:
        time.sleep(1.0)
        for job, run in [(job, run) for job, run in pending if job.done()]:
            pending.remove((job, run))
            try:
                report(job.result())
            except Exception as error:  # the job itself failed: killed, timed out, no python
                lines = str(error).strip().splitlines() or ["?"]
                report(Result(run, one_run_command(run, args), job.paths.stderr, error=lines[-1]))


def log_tail(path, lines=15):
    """The last lines of a log; tqdm's bars end their lines with carriage returns."""
    text = path.read_text(errors="replace") if path.exists() else ""
    kept = [line for line in re.split(r"[\r\n]+", text) if line.strip()]
    return "\n".join("    | " + line for line in kept[-lines:])


def describe_failure(result):
    """The report of a failed run: which, why, its command, its log and the log's last lines."""
    return (
        f"FAILED {result.run.name}: {result.error}\n    command: {result.command}\n"
        f"    log: {result.log}\n{log_tail(result.log)}"
    )


def sweep(runs, args):
    """Run what is not done yet; print a summary; the exit code: 1 if any run failed."""
    found = {run: done_folder(args.out, run) for run in runs}
    done = [folder for folder in found.values() if folder]
    pending = [run for run, folder in found.items() if not folder]
    print(f"{len(runs)} runs: {len(done)} done already, {len(pending)} to run, in {args.out}")
    uncommitted = []
    if args.commit:  # runs that finished but whose commit failed or was cut short
        uncommitted = [(folder, error) for folder in done if (error := commit_run(folder))]
    results = []
    bar = tqdm(total=len(runs), initial=len(done), unit="run", dynamic_ncols=True)

    def report(result):
        results.append(result)
        line = describe_failure(result) if result.error else f"finished {result.folder.name}"
        bar.write(line, file=sys.stderr)
        bar.update(1)

    later = []
    if args.submitit:
        run_submitit(pending, args, report)
    else:
        deadline = time.time() + args.hours * 3600 if args.hours else None
        later = run_local(pending, args.out, args.workers, args.commit, report, deadline,
                          note=lambda line: bar.write(line, file=sys.stderr))  # fmt: skip
    bar.close()
    failed = [result for result in results if result.error]
    print(f"{len(results) - len(failed)} runs finished, {len(failed)} failed")
    if later:
        tasks = Counter(run.env_id for run in later)
        counts = ", ".join(f"{env_id} {n}" for env_id, n in tasks.items())
        print(f"{len(later)} runs not started ({counts}): they would end after --hours "
              f"{args.hours:g}; run the same command again to do them")  # fmt: skip
    for result in failed:
        print(f"  failed: {result.run.name}: {result.error}")
        print(f"    command: {result.command}\n    log: {result.log}")
    for folder, error in uncommitted:
        print(f"  not committed: {folder}: {error}")
    return 1 if failed or uncommitted else 0


def main(argv=None):
    args, runs = parse_args(sys.argv[1:] if argv is None else argv)
    if args.print_commands:
        print("\n".join(one_run_command(run, args) for run in runs))
        return 0
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # `kill` stops the runs too
    try:
        return sweep(runs, args)
    except KeyboardInterrupt:
        print("sweep.py: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
