"""Sweep runner: the training scripts over a grid of scripts x env ids x seeds, resumable.

    python -m sweep --env-ids Hopper-v5 --seeds 1-5 --total-timesteps 300000 \\
        -- --eval-every 5000                    # the flags after -- go to every script as they are
    python -m sweep --preset quick                         # 20 runs, about 27 min, analysed
    python -m sweep --preset paper --workers 2 --commit    # the paper's grid: 105 runs
    python -m sweep --preset paper --print-commands > commands.txt    # GNU parallel, sbatch
    python -m sweep --preset paper --submitit --partition cpu          # Slurm via submitit

Run it from the repository's root: it reads run folders with the analysis's own code (plots/).

`--help` lists the options and the presets; sweep/README.md explains them with examples.

Each run is a subprocess of its script with one thread (`--threads 1`, OMP_NUM_THREADS=1,
MKL_NUM_THREADS=1) and MUJOCO_GL=egl, `--workers` of them at a time. The runs go seed by seed,
within a seed task by task and script by script, so that a sweep stopped halfway holds comparable
data for every variant; a preset runs its groups in turn (the paper's short pendulum tasks first).

A run is identified by its script and the flags the sweep passes to it: env id, seed, total steps,
the flags after --, and --threads 1; the flags are checked against each script's Args before the
first run starts. A run holds a lock (DIR/_running/<run>.lock, naming its host and process) while
it runs in DIR/_running/<run>/, its log beside its run folder. Once it has written its final
evaluation, the runner adds "provenance" to its config.json (the git commit; the blob of the
script and of every repository file it imports, and which of them had uncommitted changes; the
versions of python and the packages; the CPU model; all taken at launch; and the flags) and moves
the run folder into DIR, with the log inside. So DIR holds finished runs only. A sweep refuses to
start while a file its runs import has uncommitted changes, unless --allow-dirty is given, and a
run made with such changes counts as done only for a sweep with --allow-dirty. A sweep started
again skips the runs it finds done in DIR and starts every other run from scratch, after
removing what earlier attempts at it left in DIR and in DIR/_running/; a run another sweep holds,
or has finished since this one listed its runs, is skipped. A failed run is reported at once and
the sweep goes on; the exit code is 1 if any run failed or could not be committed, 2 on bad input.
With --hours H, a run starts only if the speed of the finished runs in DIR says it will end within
H hours: a run cut short starts again from scratch, so its time would be lost.
"""

import dataclasses
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import submitit
from tqdm import tqdm

from plots import cli
from plots.provenance import ROOT, SCRIPTS, GitMissing, cpu_model, git, script_args, script_version
from plots.run_folders import find_run_dirs, load_run, read_config, refusal, RunError, unusable

RESERVED = ["env_id", "seed", "total_timesteps", "threads", "runs_dir"]  # flags the sweep sets
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
RUNNING = "_running"  # DIR/_running/<run>/: a run in progress, its log beside its run folder
LOG = "sweep.log"  # the script's stdout and stderr
ASIDE = "_unreadable"  # DIR/_unreadable/: folders of a run's name whose config.json is unreadable
RECENT = 3  # --hours: a run's time is guessed from this many of the latest finished runs like it
PENDULUMS = ["InvertedPendulum-v5", "InvertedDoublePendulum-v5"]
LOCOMOTION = ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"]
# Tianshou's DDPG benchmark settings (examples/mujoco/mujoco_ddpg.py): 1e-3 for both networks,
# tau 0.005, batch 256, buffer 1e6, no L2, Gaussian noise 0.1 max action (OU with theta 1 is
# sigma N(0, 1) each step), 25,000 uniformly random actions before the first update.
# fmt: off
FIELD = [
    "--buffer-size", "1000000", "--batch-size", "256", "--actor-lr", "1e-3", "--critic-lr", "1e-3",
    "--tau", "0.005", "--critic-l2", "0", "--ou-theta", "1", "--ou-sigma", "0.1",
    "--random-steps", "25000", "--learning-starts", "25000",
]
# fmt: on


def with_flags(base, changes):
    """base's flags (name, value pairs) with the values of changes, and changes' other flags
    after."""
    pairs = dict(zip(base[::2], base[1::2]))
    return [
        token
        for item in {**pairs, **dict(zip(changes[::2], changes[1::2]))}.items()
        for token in item
    ]


# What makes the field runs differ from Tianshou's DDPG, one change at a time from the field
# settings: Tianshou's networks whole, each of their three differences from ours, and no random
# warm-up (the policy's own noisy actions before the first update, as in the paper's runs).
NO_WARM_UP = ["--random-steps", "0"]
# fmt: off
CAUSES = [
    ["--hidden-1", "256", "--hidden-2", "256", "--critic-action-layer", "1",
     "--output-init", "0.0625"],
    ["--hidden-1", "256", "--hidden-2", "256"],
    ["--critic-action-layer", "1"],
    ["--output-init", "0.0577"],  # torch's default init of the 300-unit output layers: 1/sqrt(300)
    NO_WARM_UP,
]
# fmt: on
# The settings the sensitivity study varies, one at a time, from the paper's defaults.
SENSITIVITY = [
    ["--buffer-size", "100000"],
    ["--critic-lr", "1e-4"],
    ["--critic-l2", "0"],
    ["--tau", "0.001"],
    ["--batch-size", "64"],
]
# The one setting where rank-based PER beat uniform on both tasks of the sensitivity study, on
# seeds 1-5: the replication preset tests it on seeds that played no part in finding it.
LEAD = SENSITIVITY[1]
# The quick preset's grid: on the committed runs, rank-based PER's episodes to the threshold over
# uniform's has its interval below 1 in at least 95% of draws of 10 seeds (results/preset_power/),
# and every one of them reached the threshold in under half this budget (results/paper/).
QUICK = (
    ["ddpg_uniform", "ddpg_per_rank"],
    PENDULUMS[:1],
    range(1, 11),
    25_000,
    ["--eval-every", "1000"],
)


@dataclass(frozen=True)
class Preset:
    help: str
    out: str  # the default --out, relative to the repository
    groups: list  # (scripts, env ids, seeds, total steps, pass-through flags), run in this order
    analyze: bool = False  # analyse the runs when all are done (python -m plots analyze)
    result: tuple = ()  # (section of results.md, start of the rows) printed after the analysis


# fmt: off
PRESETS = {
    "paper": Preset("Hou et al.'s five tasks at the paper's settings", "sweep/paper", [
        (SCRIPTS, PENDULUMS, range(1, 11), 50_000, ["--eval-every", "1000"]),
        (SCRIPTS, LOCOMOTION, range(1, 6), 300_000, ["--eval-every", "5000"]),
    ]),
    "quick": Preset(f"uniform against rank-based PER on {QUICK[1][0]}, {len(QUICK[2])} seeds of "
                    f"{QUICK[3]:,} steps, about 27 minutes on 2 cores, then the analysis, which "
                    "prints rank-based PER's episodes to the threshold over uniform's",
                    "runs/quick", [QUICK], analyze=True,
                    result=("The paper's measures", f"| {QUICK[1][0]} | PER, rank-based |")),
    "field": Preset("the three locomotion tasks at Tianshou's DDPG settings",
                    "sweep/field", [
        (SCRIPTS, LOCOMOTION, range(1, 6), 300_000, FIELD + ["--eval-every", "5000"]),
    ]),
    "cause": Preset("the field settings with one change each towards Tianshou's DDPG, on "
                    "Walker2d-v5 and Hopper-v5, and no warm-up on HalfCheetah-v5, 100,000 steps",
                    "sweep/cause", [
        *[(["ddpg_uniform"], LOCOMOTION[1::-1], [seed], 100_000,
           with_flags(FIELD, change) + ["--eval-every", "5000"])
          for seed in range(1, 4) for change in CAUSES],  # seed 1 of every change first
        # HalfCheetah's first look at these settings, without the warm-up, fell behind Tianshou
        (["ddpg_uniform"], LOCOMOTION[2:], range(1, 4), 100_000,
         with_flags(FIELD, NO_WARM_UP) + ["--eval-every", "5000"]),
    ]),
    "no-l2": Preset("HalfCheetah-v5 at the paper's settings without the critic's L2",
                    "sweep/no_l2", [
        (SCRIPTS, LOCOMOTION[2:], range(1, 6), 300_000,
         ["--critic-l2", "0", "--eval-every", "5000"]),
    ]),
    "sensitivity": Preset("one setting at a time from the paper's, on InvertedDoublePendulum-v5 "
                          "and Hopper-v5", "sweep/sensitivity", [
        (SCRIPTS, ["Hopper-v5"], range(1, 6), 100_000, ["--eval-every", "5000"]),
        *[(SCRIPTS, env_ids, range(1, 6), steps, setting + ["--eval-every", every])
          for setting in SENSITIVITY
          for env_ids, steps, every in [(PENDULUMS[1:], 50_000, "1000"),
                                        (["Hopper-v5"], 100_000, "5000")]],
    ]),
    "replication": Preset("rank-based PER against uniform at --critic-lr 1e-4, the sensitivity "
                          "study's one lead, on new seeds (6-10)", "sweep/replication", [
        (["ddpg_uniform", "ddpg_per_rank"], env_ids, range(6, 11), steps,
         LEAD + ["--eval-every", every])
        for env_ids, steps, every in [(PENDULUMS[1:], 50_000, "1000"),
                                      (["Hopper-v5"], 100_000, "5000")]
    ]),
    # the same runs as --env-ids Hopper-v5 Walker2d-v5 --seeds 6-10 --total-timesteps 300000
    # -- --eval-every 5000, so either command resumes the other's
    "ten-seeds": Preset("seeds 6-10 of the paper's grid on Hopper-v5 and Walker2d-v5, to make "
                        "ten seeds with sweep/paper", "sweep/seeds_6-10", [
        (SCRIPTS, LOCOMOTION[:2], range(6, 11), 300_000, ["--eval-every", "5000"]),
    ]),
    "walker2d-1m": Preset("Walker2d-v5 at the paper's settings for 1,000,000 steps, evaluated "
                          "every 10,000: uniform and rank-based PER, then proportional",
                          "sweep/walker2d_1m", [
        (["ddpg_uniform", "ddpg_per_rank"], LOCOMOTION[1:2], range(1, 6), 1_000_000,
         ["--eval-every", "10000"]),
        (["ddpg_per_proportional"], LOCOMOTION[1:2], range(1, 6), 1_000_000,
         ["--eval-every", "10000"]),
    ]),
}
# fmt: on


@dataclass(frozen=True)
class Run:
    script: str
    env_id: str
    seed: int
    total_timesteps: int
    extra: tuple = ()  # flags passed through to the script

    @property
    def name(self):
        """The start of the script's run folder name: {env_id}__{script}__{seed}. The scripts
        join it to --runs-dir as a path, so a namespaced id (ns/Name-v0) puts the run folder
        one level down, in ns/."""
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
        digest = hashlib.sha1(json.dumps(self.args).encode()).hexdigest()[:10]
        return f"{self.name.replace('/', '-')}__{digest}"


@dataclass
class Result:
    run: Run
    command: str
    log: Path
    folder: Path | None = None  # the finished run folder in DIR
    error: str | None = None  # None: the run finished
    commit_error: str | None = None  # the run finished, but git did not commit it
    skipped: str | None = None  # not run here: another process holds the run


# ---------------------------------------------------------------------------------- the grid


def expand(scripts, env_ids, seeds, total_timesteps, extra):
    """The runs of a grid, seed by seed, then task by task, then script by script."""
    return [
        Run(script, env_id, seed, total_timesteps, tuple(extra))
        for seed in seeds
        for env_id in env_ids
        for script in scripts
    ]


def preset_runs(name, scripts=None):
    """A preset's runs, group by group; with scripts, only theirs."""
    runs = [run for group in PRESETS[name].groups for run in expand(*group)]
    return [run for run in runs if scripts is None or run.script in scripts]


def flag_tokens(args):
    """(name, value) of each flag: --eval-every 100 and --eval-every=100 give ("eval-every",
    "100"), a bare --save-model or --no-save-model a value of None."""
    flags, i = [], 0
    while i < len(args):
        if not args[i].startswith("--"):
            raise ValueError(f"expected a flag, got {args[i]!r}")
        name, value = args[i][2:], None
        if "=" in name:
            name, value = name.split("=", 1)
        elif i + 1 < len(args) and not args[i + 1].startswith("--"):
            value, i = args[i + 1], i + 1
        flags.append((name, value))
        i += 1
    return flags


def flag_values(args):
    """{config key: value as text} of script flags: --eval-every 100 or --eval-every=100 gives
    {"eval_every": "100"}, a bare --save-model "true", --no-save-model {"save_model": "false"}."""
    values = {}
    for name, value in flag_tokens(args):
        if value is None and name.startswith("no-"):
            name, value = name[3:], "false"
        values[name.replace("-", "_")] = "true" if value is None else value
    return values


# ------------------------------------------------------------------------ the command line


def bad_input(message):
    """One line on stderr and exit code 2 (cli.fail, as the sweep)."""
    cli.PROG = "sweep"
    cli.fail(message)


def parse_args(argv):
    """The options and the runs they ask for; exits with code 2 on bad input."""
    cut = argv.index("--") if "--" in argv else len(argv)
    own, extra = argv[:cut], argv[cut + 1 :]
    cli.PROG = "sweep"
    parser = cli.Parser(description=__doc__.split("\n\n")[0], epilog="See sweep/README.md.")
    add = parser.add_argument
    # fmt: off
    add("--preset", choices=PRESETS, metavar="NAME",
        help="a whole grid instead of --env-ids, --seeds, --total-timesteps and the flags after "
             "--: " + "; ".join(f"{name}: {preset.help}: {len(preset_runs(name))} runs"
                                for name, preset in PRESETS.items()))
    add("--scripts", nargs="+", choices=SCRIPTS, metavar="SCRIPT",
        help="of ddpg_uniform, ddpg_per_proportional, ddpg_per_rank (default: all three; with "
             "--preset, the preset's runs of these scripts)")
    add("--env-ids", nargs="+", metavar="ENV_ID", help="Gymnasium ids")
    add("--seeds", nargs="+", help="seeds and ranges: 1-10, or 1 2 5, or 1-3 7")
    add("--total-timesteps", type=int, metavar="N", help="the steps of every run")
    add("--out", type=Path, metavar="DIR",
        help="where the run folders go (default: the preset's folder, or sweep/runs/)")
    add("--workers", type=int, default=os.cpu_count(), metavar="N",
        help="runs at a time (default: the number of cores)")
    add("--commit", action="store_true", help="git-commit each finished run's json and csv files")
    add("--allow-dirty", action="store_true",
        help="run even with uncommitted changes to a file the runs import (their text is then "
             "recorded, but no analysis pools such runs)")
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
    default_out = PRESETS[args.preset].out if args.preset else "sweep/runs"
    args.out = (args.out or ROOT / default_out).resolve()
    if args.out.exists() and not args.out.is_dir():
        bad_input(f"--out {args.out}: not a folder")
    grid = [args.env_ids, args.seeds, args.total_timesteps]
    if args.preset and (any(option is not None for option in grid) or extra):
        bad_input(
            "--preset sets the grid: drop --env-ids, --seeds, --total-timesteps "
            "and the flags after --"
        )
    if not args.preset and None in grid:
        bad_input("give --env-ids, --seeds and --total-timesteps, or --preset NAME")
    if args.workers < 1 or args.timeout_min < 1:
        bad_input("--workers and --timeout-min must be >= 1")
    if args.hours is not None and not args.hours > 0:  # not > 0: NaN too
        bad_input("--hours must be > 0")
    if args.hours is not None and (args.submitit or args.print_commands):
        bad_input("--hours is for the runs made here, not with --submitit or --print-commands")
    if args.preset:
        return args, checked(preset_runs(args.preset, args.scripts))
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
    runs = expand(scripts, args.env_ids, cli.parse_seeds(args.seeds), args.total_timesteps, extra)
    if len(set(runs)) < len(runs):
        bad_input("the grid names a run twice (a script, env id or seed given twice)")
    return args, checked(runs)


def checked(runs):
    """The runs, once every script has been shown to take its flags: before any run starts,
    since a misspelt flag would fail every run (and, abbreviated, only at its end)."""
    for script, extra in sorted({(run.script, run.extra) for run in runs}):
        if error := flag_error(list(extra), script_fields(script)):
            bad_input(f"the flags after --: {error} for {script}.py")
    return runs


def script_fields(script):
    """{flag name: type name} of the script's Args (provenance.script_args)."""
    return {name: kind for name, (kind, _) in script_args(script).items()}


def flag_error(tokens, fields):
    """Why the script would refuse these flags (a name it lacks, abbreviated or misspelt; a
    value of the wrong type; a switch given a value), or None."""
    for name, value in flag_tokens(tokens):
        key = name.replace("-", "_")
        if fields.get(key.removeprefix("no_")) == "bool" and value is None:
            continue  # --save-model, --no-save-model
        kind = fields.get(key)
        if kind is None:
            return f"--{name} is not a flag of the script (no abbreviations)"
        if kind == "bool":
            return f"--{name} is a switch: give --{name} or --no-{name}, without a value"
        if value is None:
            return f"--{name} needs a value"
        try:
            {"int": int, "float": float}.get(kind, str)(value)
        except ValueError:
            return f"--{name} {value}: not {'an' if kind == 'int' else 'a'} {kind}"
    return None


def one_run_command(run, args):
    """The shell command that runs just this run through the sweep runner (resume and all),
    from the repository's root."""
    command = [sys.executable, "-m", "sweep", "--out", str(args.out), "--scripts", run.script]
    command += ["--env-ids", run.env_id, "--seeds", str(run.seed)]
    command += ["--total-timesteps", str(run.total_timesteps)]
    command += ["--commit"] if args.commit else []
    command += ["--allow-dirty"] if args.allow_dirty else []
    command += ["--", *run.extra] if run.extra else []
    return f"cd {shlex.quote(str(ROOT))} && {shlex.join(command)}"


# ------------------------------------------------------------------- the runs on disk


def config_of(folder):
    """The run's config.json as a dict, or None where it is missing or broken."""
    try:
        return read_config(str(folder))
    except (OSError, ValueError, RunError):
        return None


def same_run(config, run):
    """Whether a run's config.json is this run's: the sweep passed it the same flags, and
    config.json holds the values asked for (so --eval-every=100 matches --eval-every 100)."""
    recorded = config.get("provenance", {}).get("args")
    wanted = flag_values(run.args)
    try:
        if recorded is None or flag_values(recorded).keys() != wanted.keys():
            return False
    except (ValueError, AttributeError, TypeError):  # args that no sweep wrote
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
    """Whether the run folder is a whole run (run_folders.unusable, provenance aside)."""
    return unusable(str(folder), allow_dirty=True) is None


def named_like(out, run):
    """The folders in out named as the run's script names its run folders."""
    where = (out / run.name).parent
    prefix = Path(run.name).name + "__"
    return sorted(f for f in where.iterdir() if f.name.startswith(prefix)) if where.is_dir() else []


def attempts(out, run):
    """The run folders in out that belong to this run, finished or not."""
    return [folder for folder in named_like(out, run) if same_run(config_of(folder) or {}, run)]


def unreadable(out, run):
    """The folders named like the run whose config.json is missing or broken: whose run they
    are cannot be told, so they are moved aside (ASIDE) when the run starts again."""
    return [folder for folder in named_like(out, run) if config_of(folder) is None]


def done_folder(out, run, allow_dirty=False):
    """The done run folder of this run in out, or None: one the analysis would use
    (run_folders.unusable; a run with uncommitted changes only with --allow-dirty)."""
    return next((f for f in attempts(out, run) if unusable(str(f), allow_dirty) is None), None)


def add_speed(speeds, folder):
    """Add a finished run's start time and steps per second to speeds ({(env id, CPU model):
    [(unix time, sps), ...]}): the last sps of its progress.csv, which counts from its start,
    evaluations included."""
    try:
        run = load_run(str(folder))
    except RunError:
        return
    if isinstance(run.provenance, dict) and refusal(run, allow_dirty=True) is None:
        speeds.setdefault((run.env_id, run.provenance.get("cpu")), []).append(
            (run.unix_time, run.progress["sps"][-1])
        )


def finished_speeds(out):
    """{(env id, CPU model): the steps per second of such finished runs in out}: read once per
    sweep."""
    speeds = {}
    for folder in find_run_dirs([str(out)])[0] if out.is_dir() else []:
        add_speed(speeds, folder)
    return speeds


def expected_seconds(run, speeds):
    """How long the run will take, at the speed of the slowest of the RECENT latest finished runs
    of the same env id on this machine's CPU model; with none, of any env id on this CPU (one CPU
    can be slower than another by more than one task is slower than another), then of the same
    env id on any CPU, then of any run; None with no finished run to go by."""
    here = cpu_model()
    for same_env, same_cpu in [(True, True), (False, True), (True, False), (False, False)]:
        pool = sorted(
            speed
            for (env_id, cpu), values in speeds.items()
            if (env_id == run.env_id or not same_env) and (cpu == here or not same_cpu)
            for speed in values
        )
        if pool:
            # The latest runs, not all: a run slowed once by a load that has since gone (a test
            # suite beside it) would otherwise hold every later estimate back.
            return run.total_timesteps / min(sps for _, sps in pool[-RECENT:])
    return None


# ------------------------------------------------------------------------------ git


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
            lines = (proc.stderr or proc.stdout).strip().splitlines() or ["?"]
            return f"git {args[0]} failed: {lines[-1]}"
    return None


# ------------------------------------------------------------------------- the run's lock


class Held(Exception):
    """Another process holds the run's lock, or finished the run after this sweep listed it:
    the message says which."""


def lock_path(out, run):
    return out / RUNNING / f"{run.key}.lock"


def holder_gone(holder, path):
    """Whether the process that wrote a lock file has ended (a stale lock)."""
    if not isinstance(holder, dict):  # unreadable: half-written, or long dead if it is old
        return time.time() - path.stat().st_mtime > 60
    if holder.get("slurm_job") and holder.get("host") != socket.gethostname():
        proc = subprocess.run(
            ["squeue", "-h", "-j", str(holder["slurm_job"])], capture_output=True, text=True
        )
        return proc.returncode == 0 and not proc.stdout.strip()
    if holder.get("host") != socket.gethostname():
        return False  # another machine's process: nothing here can tell
    try:
        os.kill(int(holder["pid"]), 0)
    except ProcessLookupError:
        return True
    except (PermissionError, KeyError, TypeError, ValueError):
        return False
    return False


def take_lock(out, run):
    """Hold the run's lock, DIR/_running/<run key>.lock, which names this host and process;
    a lock whose process has ended is taken over. Raises Held if another process holds it."""
    path = lock_path(out, run)
    path.parent.mkdir(parents=True, exist_ok=True)
    me = {
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "slurm_job": os.environ.get("SLURM_JOB_ID"),
    }
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                holder = json.loads(path.read_text())
            except FileNotFoundError:
                continue  # released meanwhile
            except (OSError, ValueError):
                holder = None
            if holder_gone(holder, path):
                path.unlink(missing_ok=True)
                continue
            who = (
                f"{holder.get('host')} pid {holder.get('pid')}" if isinstance(holder, dict) else "?"
            )
            raise Held(
                f"{who} holds {path} (another sweep is running this run; if none is, "
                "remove that file)"
            ) from None
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        return path
    raise Held(f"{path} keeps changing hands")


def release_lock(path):
    """Remove a lock file this process wrote."""
    try:
        if json.loads(path.read_text()).get("pid") == os.getpid():
            path.unlink()
    except (OSError, ValueError, AttributeError):
        pass


# ------------------------------------------------------------------------- one run


class Refused(Exception):
    """A run that must not start: the message says why."""


@dataclass
class Launch:
    run: Run
    command: list
    staging: Path  # DIR/_running/<run key>/
    provenance: dict
    proc: subprocess.Popen
    lock: Path


def clear_attempts(out, run, allow_dirty):
    """Remove every attempt at the run that is not done (describe_attempts has named them), and
    move aside the folders of its name whose config.json cannot be read."""
    for folder in attempts(out, run):
        if unusable(str(folder), allow_dirty) is not None:
            shutil.rmtree(folder)
    for folder in unreadable(out, run):
        aside = out / ASIDE / folder.relative_to(out)
        aside.parent.mkdir(parents=True, exist_ok=True)
        folder.rename(free_name(aside.parent, aside.name))


def start(run, out, allow_dirty=False):
    """Start a run that is not done, after clearing the earlier attempts at it
    (clear_attempts). Raises Held or Refused instead of starting."""
    provenance = script_version(run.script) | {"args": run.args}  # the text about to be read
    if provenance["dirty"] and not allow_dirty:
        raise Refused(f"not started: uncommitted changes in {', '.join(provenance['dirty'])}")
    lock = take_lock(out, run)
    try:
        # Sweeps side by side list their runs once, at the start: another may have finished
        # this one since, and released its lock.
        if done := done_folder(out, run, allow_dirty):
            raise Held(f"finished meanwhile by another sweep: {done}")
        clear_attempts(out, run, allow_dirty)
        staging = out / RUNNING / run.key
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        script = str(ROOT / f"{run.script}.py")
        command = [sys.executable, script, *run.args, "--runs-dir", str(staging)]
        with open(staging / LOG, "w") as log:
            env = os.environ | THREAD_ENV
            proc = subprocess.Popen(
                command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env
            )
    except BaseException:
        release_lock(lock)
        raise
    return Launch(run, command, staging, provenance, proc, lock)


def finish(launch, commit):
    """Wait for a run; if it finished, record its provenance and move it into DIR."""
    try:
        return settle(launch, commit)
    finally:
        release_lock(launch.lock)


def settle(launch, commit):
    """What finish does while it holds the run's lock."""
    code = launch.proc.wait()
    result = Result(launch.run, shlex.join(launch.command), launch.staging / LOG)
    folders = [Path(path) for path in find_run_dirs([str(launch.staging)])[0]]
    if code != 0 or len(folders) != 1:
        error = f"exit code {code}" if code else f"{len(folders)} run folders, not 1"
        return dataclasses.replace(result, error=error)
    folder, out = folders[0], launch.staging.parent.parent
    if reason := unusable(str(folder), allow_dirty=True):
        return dataclasses.replace(result, error=f"not a whole run: {reason}")
    config = config_of(folder)
    config["runs_dir"] = os.path.relpath(out, ROOT)  # where the folder is about to move
    config["provenance"] = launch.provenance
    if not same_run(config, launch.run):
        return dataclasses.replace(result, error="config.json lacks a flag as given")
    # Only finished runs get provenance, so that no analysis pools a run left in _running/.
    (folder / "config.json").write_text(json.dumps(config, indent=2))
    os.replace(launch.staging / LOG, folder / LOG)
    relative = folder.relative_to(launch.staging)  # ns/Name-v0__... for a namespaced id
    final = free_name((out / relative).parent, relative.name)
    final.parent.mkdir(parents=True, exist_ok=True)
    folder.rename(final)
    shutil.rmtree(launch.staging)
    commit_error = commit_run(final) if commit else None
    return dataclasses.replace(result, log=final / LOG, folder=final, commit_error=commit_error)


def free_name(out, name):
    """out/name, or, if a run of the same name is there already (two runs of one script, env id
    and seed started in the same second, with other flags), the first later second that is free."""
    stem, unix_time = name.rsplit("__", 1)
    while (out / name).exists():
        unix_time = str(int(unix_time) + 1)
        name = f"{stem}__{unix_time}"
    return out / name


def run_one(run, out, commit, allow_dirty=False):
    """One run from start to end: what a submitit job does."""
    try:
        launch = start(run, out, allow_dirty)
    except (Held, Refused) as reason:
        return refused_result(run, out, reason)
    return finish(launch, commit)


def refused_result(run, out, reason):
    """The result of a run that did not start: skipped (another holds it) or refused."""
    result = Result(run, "", out / RUNNING / run.key / LOG)
    if isinstance(reason, Held):
        return dataclasses.replace(result, skipped=str(reason))
    return dataclasses.replace(result, error=str(reason))


# -------------------------------------------------------------------- many runs


def run_local(runs, out, workers, commit, report, deadline=None, note=print, allow_dirty=False):
    """Run the runs here, `workers` at a time, reporting each result as it comes. With a
    deadline (a time.time()), a run expected to end after it is not started: the runs not
    started are returned."""
    queue, running, later = list(runs), [], []
    speeds = finished_speeds(out) if deadline else {}  # read once; each finished run adds its own
    try:
        while queue or running:
            while queue and len(running) < workers:
                run = queue.pop(0)
                seconds = expected_seconds(run, speeds) if deadline else None  # None: it starts
                if seconds and time.time() + seconds > deadline:
                    if not later:  # the others that do not fit are counted in the summary
                        left = max(deadline - time.time(), 0)
                        note(
                            f"not started: {run.name}: about {seconds / 60:.0f} min, "
                            f"{left / 60:.0f} min left; the summary counts any others"
                        )
                    later.append(run)
                    continue
                try:
                    running.append(start(run, out, allow_dirty))
                except (Held, Refused) as reason:
                    report(refused_result(run, out, reason))
            time.sleep(0.2)
            for launch in [launch for launch in running if launch.proc.poll() is not None]:
                running.remove(launch)
                result = finish(launch, commit)
                if deadline and result.folder:
                    add_speed(speeds, result.folder)
                report(result)
    finally:
        for launch in running:  # interrupted: leave no run going on without its runner
            launch.proc.terminate()
            launch.proc.wait()
            release_lock(launch.lock)
    return later


def run_submitit(runs, args, report):
    """Submit the runs as one job array through submitit and report each result as it comes.
    Interrupted, it cancels the jobs it submitted (or says how to)."""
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
    jobs = executor.map_array(
        run_one, runs, [args.out] * n, [args.commit] * n, [args.allow_dirty] * n
    )
    pending = list(zip(jobs, runs))
    try:
        while pending:
            time.sleep(1.0)
            for job, run in [(job, run) for job, run in pending if job.done()]:
                pending.remove((job, run))
                try:
                    report(job.result())
                except Exception as error:  # the job itself failed: killed, timed out, no python
                    lines = str(error).strip().splitlines() or ["?"]
                    report(
                        Result(run, one_run_command(run, args), job.paths.stderr, error=lines[-1])
                    )
    except KeyboardInterrupt:
        cancel(job for job, _ in pending)
        raise


def cancel(jobs):
    """Cancel submitit jobs; print what was cancelled, or how to cancel what was not."""
    cancelled, left = [], []
    for job in jobs:
        try:
            job.cancel(check=True)
            cancelled.append(str(job.job_id))
        except Exception:  # the scheduler refused or is unreachable
            left.append(str(job.job_id))
    if cancelled:
        print(f"sweep: cancelled {len(cancelled)} jobs: {' '.join(cancelled)}", file=sys.stderr)
    if left:
        print(
            f"sweep: could not cancel {len(left)} jobs; cancel them with: scancel {' '.join(left)}",
            file=sys.stderr,
        )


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


def uncommitted_files(runs):
    """The files the runs import that have uncommitted changes."""
    scripts = {run.script for run in runs}
    return sorted({name for script in scripts for name in script_version(script)["dirty"]})


def describe_attempts(out, runs, allow_dirty):
    """A line for each folder of these runs that is not done, with the reason, and for each
    folder of their names whose config.json cannot be read: what the runs' starts clear."""
    lines = []
    for run in runs:
        for folder in attempts(out, run):
            if reason := unusable(str(folder), allow_dirty):
                lines.append(f"not done: {folder}: {reason}; removed when the run starts again")
        for folder in unreadable(out, run):
            lines.append(
                f"not done: {folder}: config.json is missing or broken; moved to "
                f"{out / ASIDE} when the run starts again"
            )
    return lines


def report_line(result):
    """What the sweep prints as a run ends: failed, skipped, or finished (and committed?)."""
    if result.error:
        return describe_failure(result)
    if result.skipped:
        return f"skipped {result.run.name}: {result.skipped}"
    line = f"finished {result.folder.name}"
    return line + (f"; not committed: {result.commit_error}" if result.commit_error else "")


def sweep(runs, args):
    """Run what is not done yet; print a summary; the exit code: 1 if any run failed or was not
    committed, 2 if a file the runs import has uncommitted changes (without --allow-dirty)."""
    found = {run: done_folder(args.out, run, args.allow_dirty) for run in runs}
    done = [folder for folder in found.values() if folder]
    pending = [run for run, folder in found.items() if not folder]
    if pending and not args.allow_dirty and (changed := uncommitted_files(pending)):
        bad_input(
            f"uncommitted changes in {', '.join(changed)}: commit them first, or pass "
            "--allow-dirty (no analysis pools such runs)"
        )
    print(f"{len(runs)} runs: {len(done)} done already, {len(pending)} to run, in {args.out}")
    for line in describe_attempts(args.out, pending, args.allow_dirty):
        print(line, file=sys.stderr)
    uncommitted = []
    if args.commit:  # runs that finished but whose commit failed or was cut short
        uncommitted = [(folder, error) for folder in done if (error := commit_run(folder))]
    results = []
    bar = tqdm(total=len(runs), initial=len(done), unit="run", dynamic_ncols=True)

    def report(result):
        results.append(result)
        bar.write(report_line(result), file=sys.stderr)
        bar.update(1)

    later = []
    if args.submitit:
        run_submitit(pending, args, report)
    else:
        deadline = time.time() + args.hours * 3600 if args.hours else None
        later = run_local(
            pending,
            args.out,
            args.workers,
            args.commit,
            report,
            deadline,
            note=lambda line: bar.write(line, file=sys.stderr),
            allow_dirty=args.allow_dirty,
        )
    bar.close()
    failed = [result for result in results if result.error]
    skipped = [result for result in results if result.skipped]
    uncommitted += [(r.folder, r.commit_error) for r in results if r.commit_error]
    ran = len(results) - len(failed) - len(skipped)
    print(
        f"{ran} runs finished, {len(failed)} failed"
        + (f", {len(skipped)} skipped (another sweep's)" if skipped else "")
    )
    if later:
        tasks = Counter(run.env_id for run in later)
        counts = ", ".join(f"{env_id} {n}" for env_id, n in tasks.items())
        print(
            f"{len(later)} runs not started ({counts}): they would end after --hours "
            f"{args.hours:g}; run the same command again to do them"
        )
    for result in failed:
        print(f"  failed: {result.run.name}: {result.error}")
        print(f"    command: {result.command}\n    log: {result.log}")
    for result in skipped:
        print(f"  skipped: {result.run.name}: {result.skipped}")
    for folder, error in uncommitted:
        print(f"  not committed (the run is kept): {folder}: {error}")
    return 1 if failed or uncommitted else 0


def print_commands(runs, args):
    """One command line per run on stdout; a reader that stops early (`| head`) is no error."""
    try:
        print("\n".join(one_run_command(run, args) for run in runs), flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing left to flush
    return 0


def main(argv=None):
    args, runs = parse_args(sys.argv[1:] if argv is None else argv)
    if args.print_commands:
        return print_commands(runs, args)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # `kill` stops the runs too
    cli.make_out(str(args.out))
    try:
        code = sweep(runs, args)
    except KeyboardInterrupt:
        print("sweep: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    except GitMissing as error:
        bad_input(f"{error}: the sweep records which commit each run ran")
    except OSError as error:  # a full disk, a folder made read-only meanwhile
        cli.fail(f"cannot write in {args.out}: {error.strerror or error}", code=1)
    if code == 0 and args.preset and PRESETS[args.preset].analyze and not args.submitit:
        code = analyze(args.out)
        if code == 0 and PRESETS[args.preset].result:
            code = show_result(args.out / "_analysis" / "results.md", *PRESETS[args.preset].result)
    return code


def analyze(out):
    """Draw the figures and tables of the runs in out, into out/_analysis/."""
    command = [sys.executable, "-m", "plots", "analyze", str(out), "--out", str(out / "_analysis")]
    print(f"analysing: {shlex.join(command)}", flush=True)
    return subprocess.run(command, cwd=ROOT).returncode


def show_result(results, section, start):
    """Print the heading and the rows starting with `start` of one table of results.md; 0, or 1
    (with one line on stderr) where results.md has no such table."""
    text = results.read_text().split(f"\n## {section}\n", 1)[-1].split("\n## ", 1)[0]
    table = [line for line in text.splitlines() if line.startswith("|")]
    rows = [line for line in table[1:] if line.startswith(start)]
    if not rows:
        print(f"sweep: {results} has no row {start} under {section!r}", file=sys.stderr)
        return 1
    print(f"{section} ({results}):", table[0], *rows, sep="\n")
    return 0
