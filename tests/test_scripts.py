"""Tests of the three training scripts as programs and of their non-buffer components.

* import without side effects, `Args` defaults, `--help`
* OUNoise dynamics and statistics
* bad command-line input: exit code 2, one line on stderr, no runs folder
* end-to-end runs on Pendulum-v1 and InvertedPendulum-v5 (subprocesses, cwd = a tmp dir)
* same seed twice gives the same episodic returns
* Ctrl-C: exit code 130, one line on stderr, the logs whole
* truncation vs termination in the stored transitions (in-process, TinyChain-v0)
* the networks: their layers, where the critic takes the action, their initialisation

Every program run is made once by a module-scoped fixture and checked by several tests.
The end-to-end runs are real subprocesses (two at a time); the quick-exit runs (--help,
bad input) share one torch import through a forking driver (see FORK_DRIVER).
"""

import csv
import dataclasses
import importlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats

import faulty_envs  # the environments that break the scripts' rules (tests/ is on sys.path)
import tiny_env  # registers TinyChain-v0
from stepper import run_in_process

REPO = Path(__file__).resolve().parent.parent
UNIFORM = "ddpg_uniform"
PROPORTIONAL = "ddpg_per_proportional"
RANK = "ddpg_per_rank"
SCRIPTS = [UNIFORM, PROPORTIONAL, RANK]
PER_SCRIPTS = [PROPORTIONAL, RANK]
WORKERS = 2  # parallel subprocesses (this machine has 2 cores)
P_THRESHOLD = 1e-3

COMMON_DEFAULTS = {
    "total_timesteps": 1000000,
    "buffer_size": 10000,
    "batch_size": 32,
    "gamma": 0.99,
    "tau": 0.01,
    "actor_lr": 1e-4,
    "critic_lr": 1e-3,
    "random_steps": 0,  # the paper's runs: the policy acts from the first step
    "hidden_1": 400,  # the paper's networks (Lillicrap et al.'s)
    "hidden_2": 300,
    "critic_action_layer": 2,
    "output_init": 3e-3,
}
PER_DEFAULTS = {
    RANK: {"alpha": 0.7, "beta0": 0.5},
    PROPORTIONAL: {"alpha": 0.6, "beta0": 0.4, "eps": 1e-6},
    UNIFORM: {},
}
COMMON_FLAGS = [
    "--env-id", "--seed", "--total-timesteps", "--learning-starts", "--random-steps", "--buffer-size",
    "--batch-size", "--gamma", "--tau", "--actor-lr", "--critic-lr", "--eval-every",
    "--eval-episodes", "--capture-video", "--no-capture-video", "--save-model",
    "--no-save-model", "--cuda", "--no-cuda", "--torch-deterministic", "--runs-dir", "--threads",
    "--hidden-1", "--hidden-2", "--critic-action-layer", "--output-init",
]  # fmt: skip
EXTRA_FLAGS = {
    UNIFORM: [],
    RANK: ["--alpha", "--beta0"],
    PROPORTIONAL: ["--alpha", "--beta0", "--eps"],
}

PROGRESS_COLUMNS = {
    "global_step",
    "episodic_return",
    "episodic_length",
    "sps",
    "qf_loss",
    "actor_loss",
    "q_value",
    "replay_age",
    "replay_abs_td",
}
PER_PROGRESS_COLUMNS = {"beta", "mean_weight", "ess", "max_priority"}
EVAL_COLUMNS = {"global_step", "eval_return_mean", "eval_return_std"}

# Pendulum-v1: cost per step = th^2 + 0.1*thdot^2 + 0.001*u^2, |th| <= pi, |thdot| <= 8, |u| <= 2
PENDULUM_MAX_COST = math.pi**2 + 0.1 * 8**2 + 0.001 * 2**2


# --------------------------------------------------------------------------- helpers


def script_path(script):
    return REPO / f"{script}.py"


def load(script):
    return importlib.import_module(script)


def field_name(flag):
    return flag.lstrip("-").replace("-", "_")


def subprocess_env():
    env = dict(os.environ)
    env.update(
        OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MUJOCO_GL="egl", PYTHONDONTWRITEBYTECODE="1"
    )
    # --env-id faulty_envs:<id> imports tests/faulty_envs.py, as gymnasium's module:id syntax does
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in [str(Path(__file__).resolve().parent), env.get("PYTHONPATH")] if p
    )
    return env


@dataclasses.dataclass
class Run:
    """A finished subprocess: what it was given and what it left behind."""

    script: str
    args: list
    cwd: Path
    returncode: int
    stdout: str
    stderr: str
    started: float
    finished: float

    def describe(self):
        return (
            f"{self.script} {' '.join(self.args)} (cwd {self.cwd}) -> rc {self.returncode}\n"
            f"--- stdout (tail) ---\n{self.stdout[-3000:]}\n"
            f"--- stderr (tail) ---\n{self.stderr[-3000:]}"
        )


def run_script(script, args, cwd, timeout=300):
    cwd = Path(cwd)
    cwd.mkdir(parents=True, exist_ok=True)
    started = time.time()
    proc = subprocess.run(
        [sys.executable, str(script_path(script)), *args],
        cwd=cwd, env=subprocess_env(), capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    return Run(
        script, list(args), cwd, proc.returncode, proc.stdout, proc.stderr, started, time.time()
    )


# Runs many short-lived script invocations (--help, bad input) for the price of one torch
# import: a driver process imports the heavy libraries once, then forks a child per job,
# and each child runs the script as `python SCRIPT ARGS...` would (cwd, argv, sys.path[0],
# fds 1 and 2 redirected, exit status). What importing the scripts writes is checked on its
# own by test_import_has_no_side_effects, with a fresh interpreter.
FORK_DRIVER = r"""
import json, os, runpy, sys, traceback
import gymnasium, numpy, torch, tqdm  # the expensive imports, once

def run(job):
    os.chdir(job["cwd"])
    sys.argv = [job["script"], *job["args"]]
    sys.path.insert(0, os.path.dirname(job["script"]))
    for fd, path in ((1, job["stdout"]), (2, job["stderr"])):
        os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), fd)
    try:
        runpy.run_path(job["script"], run_name="__main__")
        code = 0
    except SystemExit as e:  # what the interpreter does with sys.exit(code)
        if e.code is None or isinstance(e.code, int):
            code = e.code or 0
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)

codes = []
for job in json.load(sys.stdin):
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        run(job)
    codes.append(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
print(json.dumps(codes))
"""


def run_scripts_forked(jobs, timeout=300):
    """jobs: dict key -> (script, args, cwd); returns dict key -> Run (see FORK_DRIVER)."""
    specs = []
    for script, args, cwd in jobs.values():
        cwd = Path(cwd)
        cwd.mkdir(parents=True, exist_ok=True)
        out_dir = Path(str(cwd) + "-io")  # beside cwd, so that cwd only holds what the script made
        out_dir.mkdir()
        specs.append(
            {
                "script": str(script_path(script)),
                "args": list(args),
                "cwd": str(cwd),
                "stdout": str(out_dir / "stdout"),
                "stderr": str(out_dir / "stderr"),
            }
        )
    started = time.time()
    proc = subprocess.run(
        [sys.executable, "-c", FORK_DRIVER], input=json.dumps(specs),
        env=subprocess_env(), capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    codes = json.loads(proc.stdout.splitlines()[-1])
    finished = time.time()
    return {
        key: Run(
            script,
            list(args),
            Path(spec["cwd"]),
            code,
            Path(spec["stdout"]).read_text(),
            Path(spec["stderr"]).read_text(),
            started,
            finished,
        )
        for (key, (script, args, _)), spec, code in zip(jobs.items(), specs, codes)
    }


def run_python(code, cwd, timeout=120, path=None):
    """`python -c code` in cwd; path, if given, goes first on PYTHONPATH."""
    env = subprocess_env()
    if path:
        env["PYTHONPATH"] = os.pathsep.join([str(path), env["PYTHONPATH"]])
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return proc


def run_all(jobs):
    """jobs: dict key -> zero-argument callable; runs them WORKERS at a time."""
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        futures = {key: pool.submit(job) for key, job in jobs.items()}
        return {key: f.result() for key, f in futures.items()}


def read_csv(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames or [], list(reader)


def column(rows, name):
    return np.array(
        [float(r[name]) if r[name] not in ("", None) else np.nan for r in rows], dtype=np.float64
    )


def run_dir(run):
    """The single run folder the program created under cwd/runs."""
    runs = run.cwd / "runs"
    assert runs.is_dir(), run.describe()
    dirs = [p for p in runs.iterdir() if p.is_dir()]
    assert len(dirs) == 1, (dirs, run.describe())
    return dirs[0]


def flag_value(args, flag):
    i = len(args) - 1 - args[::-1].index(flag)
    return args[i + 1]


def expected_value(args, name, default):
    """The value a field should get from a command line (the last occurrence wins)."""
    flag = "--" + name.replace("_", "-")
    if isinstance(default, bool):
        switches = [a for a in args if a in (flag, "--no-" + name.replace("_", "-"))]
        return switches[-1] == flag if switches else default
    if flag not in args:
        return default
    text = flag_value(args, flag)
    if isinstance(default, int):
        return int(text)
    if isinstance(default, float):
        return float(text)
    return text


def numbers_in(text):
    return [float(t) for t in re.findall(r"(?<![\w.])-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?", text)]


def help_chunk(help_text, flag):
    """The lines of a --help text that describe one option."""
    lines = help_text.splitlines()
    pattern = re.compile(rf"(?<![\w-]){re.escape(flag)}(?![\w-])")
    for i, line in enumerate(lines):
        if line.lstrip().startswith("-") and pattern.search(line):
            chunk = [line]
            for nxt in lines[i + 1 :]:
                if nxt.lstrip().startswith("-"):
                    break
                chunk.append(nxt)
            return "\n".join(chunk)
    return None


# --------------------------------------------------------------------------- import, Args, --help


@pytest.fixture(scope="module")
def import_results(tmp_path_factory):
    # Folders are made here, before the threads start: tmp_path_factory is not thread-safe.
    folders = {s: tmp_path_factory.mktemp(f"import-{s}") for s in SCRIPTS}

    def job(script):
        return folders[script], run_python(f"import {script}", folders[script], path=REPO)

    return run_all({s: (lambda s=s: job(s)) for s in SCRIPTS})


@pytest.mark.parametrize("script", SCRIPTS)
def test_import_has_no_side_effects(script, import_results):
    cwd, proc = import_results[script]
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    assert proc.stderr == ""  # would also break the one-line-on-stderr contract of bad input
    assert list(cwd.iterdir()) == []  # no runs/, videos/, files


@pytest.mark.parametrize("script", SCRIPTS)
def test_module_interface(script):
    module = load(script)
    for name in ("Args", "make_env", "OUNoise", "Actor", "QNetwork", "ReplayBuffer"):
        assert hasattr(module, name), name
        assert callable(getattr(module, name)), name
    assert dataclasses.is_dataclass(module.Args)
    fields = {f.name for f in dataclasses.fields(module.Args)}
    expected = {
        field_name(f) for f in COMMON_FLAGS + EXTRA_FLAGS[script] if not f.startswith("--no-")
    }
    assert expected <= fields, expected - fields


@pytest.mark.parametrize("script", SCRIPTS)
def test_args_defaults(script):
    args = load(script).Args()
    for name, value in {**COMMON_DEFAULTS, **PER_DEFAULTS[script]}.items():
        assert getattr(args, name) == value, name
    assert args.runs_dir == "runs"


@pytest.fixture(scope="module")
def help_results(tmp_path_factory):
    return run_scripts_forked(
        {s: (s, ["--help"], tmp_path_factory.mktemp(f"help-{s}")) for s in SCRIPTS}
    )


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_lists_every_flag_with_its_default(script, help_results):
    run = help_results[script]
    assert run.returncode == 0, run.describe()
    for flag in COMMON_FLAGS + EXTRA_FLAGS[script]:
        assert help_chunk(run.stdout, flag) is not None, f"{flag} missing from --help"
    for name, value in {**COMMON_DEFAULTS, **PER_DEFAULTS[script]}.items():
        chunk = help_chunk(run.stdout, "--" + name.replace("_", "-"))
        shown = numbers_in(chunk)
        assert any(math.isclose(x, value, rel_tol=1e-12) for x in shown), (name, value, chunk)
    assert not (run.cwd / "runs").exists()
    # theta = 1 removes the memory of the OU process: x = sigma N(0, 1), Tianshou's and TD3's noise
    assert "independent Gaussian" in " ".join(help_chunk(run.stdout, "--ou-theta").split())


# --------------------------------------------------------------------------- OUNoise


def ou_path(script, size, steps, theta, sigma, seed):
    noise = load(script).OUNoise(size, theta=theta, sigma=sigma, rng=np.random.default_rng(seed))
    return np.stack([noise.sample() for _ in range(steps)])


# (theta, sigma): the defaults, and another pair so that the defaults cannot be baked in
OU_PARAMS = [(0.15, 0.2), (0.4, 1.3)]


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("theta,sigma", OU_PARAMS)
def test_ou_stationary_mean_and_variance(script, theta, sigma):
    size, burn_in = 20000, 150  # (1-theta)^(2*burn_in) is negligible: x is stationary
    path = ou_path(script, size, burn_in + 1, theta, sigma, seed=1)
    x = path[-1]  # one time step: independent across the components
    variance = sigma**2 / (theta * (2 - theta))
    z = x.mean() / math.sqrt(variance / size)
    assert 2 * stats.norm.sf(abs(z)) > P_THRESHOLD, z
    chi2 = float(np.sum(x**2) / variance)  # mean known to be 0: chi-square with `size` dof
    assert 2 * min(stats.chi2.cdf(chi2, size), stats.chi2.sf(chi2, size)) > P_THRESHOLD, chi2 / size


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("theta,sigma", OU_PARAMS)
def test_ou_increments_and_autocorrelation(script, theta, sigma):
    size, burn_in = 20000, 150
    path = ou_path(script, size, burn_in + 2, theta, sigma, seed=2)
    x0, x1 = path[-2], path[-1]
    # lag-1 autocorrelation 1 - theta (least-squares slope, its standard error sqrt((1-rho^2)/n))
    rho = 1 - theta
    slope = float(np.sum(x0 * x1) / np.sum(x0**2))
    z = (slope - rho) / math.sqrt((1 - rho**2) / size)
    assert 2 * stats.norm.sf(abs(z)) > P_THRESHOLD, (slope, rho)
    # the innovation x1 - (1-theta) x0 is sigma * N(0, 1), independent of x0
    innovation = (x1 - rho * x0) / sigma
    chi2 = float(np.sum(innovation**2))
    assert 2 * min(stats.chi2.cdf(chi2, size), stats.chi2.sf(chi2, size)) > P_THRESHOLD, chi2 / size
    r = stats.pearsonr(innovation, x0)
    assert r.pvalue > P_THRESHOLD, r


@pytest.mark.parametrize("script", SCRIPTS)
def test_ou_reset_returns_state_to_zero(script):
    """Two noises on equal generators consume the same normals; after reset the one
    differs from the other by exactly (1-theta) times the pre-reset state."""
    module = load(script)
    size, theta, sigma, steps = 6, 0.3, 0.7, 25
    a = module.OUNoise(size, theta=theta, sigma=sigma, rng=np.random.default_rng(5))
    b = module.OUNoise(size, theta=theta, sigma=sigma, rng=np.random.default_rng(5))
    for _ in range(steps):
        xa, xb = a.sample(), b.sample()
    np.testing.assert_array_equal(xa, xb)
    assert np.all(xb != 0)
    a.reset()
    ya, yb = a.sample(), b.sample()
    assert ya.shape == (size,)
    np.testing.assert_allclose(yb - ya, (1 - theta) * xb, rtol=1e-6, atol=1e-6)
    # the first sample after reset is N(0, sigma^2), not stationary N(0, sigma^2/(theta(2-theta)))
    big = module.OUNoise(20000, theta=theta, sigma=sigma, rng=np.random.default_rng(6))
    for _ in range(30):
        big.sample()
    big.reset()
    first = big.sample() / sigma
    chi2 = float(np.sum(first**2))
    assert 2 * min(stats.chi2.cdf(chi2, first.size), stats.chi2.sf(chi2, first.size)) > P_THRESHOLD


@pytest.mark.parametrize("script", SCRIPTS)
def test_ou_same_seed_same_sequence(script):
    a = ou_path(script, 4, 50, 0.15, 0.2, seed=9)
    b = ou_path(script, 4, 50, 0.15, 0.2, seed=9)
    c = ou_path(script, 4, 50, 0.15, 0.2, seed=10)
    assert a.shape == (50, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# --------------------------------------------------------------------------- bad input

# A valid, tiny run; each bad case appends flags that override it (the last occurrence wins).
BAD_BASE = (
    "--env-id Pendulum-v1 --total-timesteps 40 --learning-starts 64 --eval-every 1000"
    " --eval-episodes 1 --no-capture-video --no-save-model"
).split()
COMMON_BAD = {
    # case: (extra flags, the one-line message must contain one of these, case-insensitive)
    "non-box-action-space": (["--env-id", "CartPole-v1"], ["Box"]),
    "unknown-env": (["--env-id", "NoSuchEnv-v0"], ["NoSuchEnv-v0"]),
    "batch-size-zero": (["--batch-size", "0"], ["batch-size", "batch_size"]),
    "buffer-smaller-than-batch": (
        ["--buffer-size", "16", "--batch-size", "32"],
        ["buffer-size", "buffer_size"],
    ),
    "gamma-above-one": (["--gamma", "1.5"], ["gamma"]),
    "total-timesteps-zero": (["--total-timesteps", "0"], ["total-timesteps", "total_timesteps"]),
    "random-steps-negative": (["--random-steps", "-1"], ["random-steps"]),
    "hidden-zero": (["--hidden-2", "0"], ["hidden-2"]),
    "action-layer-three": (["--critic-action-layer", "3"], ["critic-action-layer"]),
    "output-init-zero": (["--output-init", "0"], ["output-init"]),
    "unparseable-batch-size": (["--batch-size", "abc"], ["batch-size", "batch_size"]),
    # values that used to pass the checks and fail later, or never
    "seed-negative": (["--seed", "-1"], ["--seed"]),
    "seed-too-large": (["--seed", str(2**64)], ["--seed"]),
    "actor-lr-inf": (["--actor-lr", "inf"], ["learning rates must be finite"]),
    "critic-lr-nan": (["--critic-lr", "nan"], ["learning rates"]),
    "critic-l2-inf": (["--critic-l2", "inf"], ["--critic-l2 must be finite"]),
    "output-init-inf": (["--output-init", "inf"], ["--output-init must be finite"]),
    "ou-sigma-inf": (["--ou-sigma", "inf"], ["--ou-sigma be finite"]),
    "threads-above-cpus": (["--threads", "1000"], ["--threads"]),
    "buffer-too-large": (["--buffer-size", str(10**12)], ["GiB"]),
    "networks-too-large": (["--hidden-1", str(10**6), "--hidden-2", str(10**6)], ["GiB"]),
    "huge-buffer": (["--buffer-size", str(10**30)], ["--buffer-size must be < 2^63"]),
    # environments that cannot be trained on (tests/faulty_envs.py)
    "env-constructor-raises": (["--env-id", "faulty_envs:Raises-v0"], ["licence has expired"]),
    "env-wrong-observation-shape": (["--env-id", "faulty_envs:WrongShape-v0"], ["shape (4,)"]),
    "env-empty-action-space": (["--env-id", "faulty_envs:EmptyAction-v0"], ["empty"]),
    "env-no-render-mode-with-video": (
        ["--env-id", "faulty_envs:NoRenderMode-v0", "--capture-video"],
        ["render_mode"],
    ),
}
PER_BAD = {
    "alpha-negative": (["--alpha", "-0.1"], ["alpha"]),
    "beta0-above-one": (["--beta0", "1.5"], ["beta0"]),
    "alpha-inf": (["--alpha", "inf"], ["alpha"]),
}
VARIANT_BAD = {
    # (|TD error| + eps)^alpha overflows float64 for the largest float32 |TD error|
    PROPORTIONAL: {
        "alpha-overflows-float64": (["--alpha", "8"], ["alpha"]),
        "eps-inf": (["--eps", "inf"], ["--eps must be finite"]),
    },
    # 10000^-100 underflows float64
    RANK: {"alpha-underflows-float64": (["--alpha", "100", "--buffer-size", "10000"], ["alpha"])},
}
BAD_CASES = (
    [(s, c) for s in SCRIPTS for c in COMMON_BAD]
    + [(s, c) for s in PER_SCRIPTS for c in PER_BAD]
    + [(s, c) for s in PER_SCRIPTS for c in VARIANT_BAD[s]]
)


def bad_case(script, case):
    return {**COMMON_BAD, **PER_BAD, **VARIANT_BAD.get(script, {})}[case]


@pytest.fixture(scope="module")
def bad_input_results(tmp_path_factory):
    return run_scripts_forked(
        {
            (s, c): (s, BAD_BASE + bad_case(s, c)[0], tmp_path_factory.mktemp(f"bad-{s}-{c}"))
            for s, c in BAD_CASES
        }
    )


@pytest.mark.parametrize("script,case", BAD_CASES)
def test_bad_input_exits_2_with_one_line(script, case, bad_input_results):
    run = bad_input_results[(script, case)]
    _, needles = bad_case(script, case)
    assert run.returncode == 2, run.describe()
    assert "Traceback" not in run.stderr, run.describe()
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and lines[0].strip(), run.describe()
    assert any(n.lower() in lines[0].lower() for n in needles), (needles, lines[0])
    assert not (run.cwd / "runs").exists(), run.describe()


def parses(script, flags):
    """Does the script's parse_args accept these flags (in-process, no run)?"""
    try:
        load(script).parse_args(flags)
        return True
    except SystemExit:
        return False


@pytest.mark.parametrize("eps", [1e-300, 1e-6, 1e-2, 1.0])
@pytest.mark.parametrize("buffer_size", [100, 10_000, 1_000_000])
def test_proportional_alpha_bound_is_where_float64_priorities_stop(eps, buffer_size, capsys):
    """The largest alpha: (float32 max + eps)^alpha * buffer_size <= float64 max, and
    eps^alpha >= the smallest normal float64 (flush-to-zero would make it 0)."""
    f64 = np.finfo(np.float64)
    bound = (math.log(f64.max) - math.log(buffer_size)) / math.log(np.finfo(np.float32).max + eps)
    if eps < 1:
        bound = min(bound, math.log(f64.tiny) / math.log(eps))
    flags = ["--eps", str(eps), "--buffer-size", str(buffer_size)]
    assert parses(PROPORTIONAL, flags + ["--alpha", repr(bound * (1 - 1e-9))])
    assert not parses(PROPORTIONAL, flags + ["--alpha", repr(bound * (1 + 1e-9))])
    assert "--alpha" in capsys.readouterr().err


@pytest.mark.parametrize("buffer_size", [100, 10_000, 1_000_000])
def test_rank_alpha_bound_is_where_the_last_rank_weight_stops(buffer_size, capsys):
    """The largest alpha keeps buffer_size^-alpha a normal float64."""
    bound = -math.log(np.finfo(np.float64).tiny) / math.log(buffer_size)
    flags = ["--buffer-size", str(buffer_size)]
    assert parses(RANK, flags + ["--alpha", repr(bound * (1 - 1e-9))])
    assert not parses(RANK, flags + ["--alpha", repr(bound * (1 + 1e-9))])
    assert "--alpha" in capsys.readouterr().err


def test_a_run_too_short_to_learn_says_so(tmp_path):
    """--learning-starts past --total-timesteps is allowed (a quick trial of the loop), but the
    run that never updates says so, in one line; at --learning-starts equal to it, one update."""
    flags = "--env-id Pendulum-v1 --total-timesteps 40 --eval-every 1000 --eval-episodes 1"
    jobs = {
        (script, starts): (
            script,
            [*flags.split(), "--learning-starts", starts],
            tmp_path / (script + starts),
        )
        for script in SCRIPTS
        for starts in ("41", "40")
    }
    note = "note: --learning-starts > --total-timesteps: this run makes no update"
    for (script, starts), run in run_scripts_forked(jobs).items():
        assert run.returncode == 0, run.describe()
        notes = [line for line in run.stderr.splitlines() if ": note: " in line]
        assert notes == ([f"{script}.py: {note}"] if starts == "41" else []), run.describe()


# --------------------------------------------------------------------------- end to end

E2E_COMMON = (
    "--total-timesteps 300 --learning-starts 100 --eval-episodes 1 --no-capture-video --no-cuda"
    " --torch-deterministic --threads 1"
).split()
PENDULUM_ARGS = "--env-id Pendulum-v1 --seed 1 --eval-every 200 --save-model".split()
# non-default hyperparameters, to check that config.json records the flags
INVERTED_ARGS = (
    "--env-id InvertedPendulum-v5 --seed 3 --eval-every 150 --no-save-model --gamma 0.98"
    " --tau 0.02 --actor-lr 0.0003 --critic-lr 0.002 --buffer-size 5000 --batch-size 16"
).split()
INVERTED_EXTRA = {
    UNIFORM: [],
    RANK: "--alpha 0.5 --beta0 0.3".split(),
    PROPORTIONAL: "--alpha 0.5 --beta0 0.3 --eps 1e-05".split(),
}


def e2e_args(script, env_key):
    if env_key == "pendulum":
        return E2E_COMMON + PENDULUM_ARGS
    return E2E_COMMON + INVERTED_ARGS + INVERTED_EXTRA[script]


# (script, env, repeat): the InvertedPendulum run is repeated to check determinism
E2E_RUNS = [(s, env, 0) for s in SCRIPTS for env in ("pendulum", "inverted")] + [
    (s, "inverted", 1) for s in SCRIPTS
]
E2E_KEYS = [(s, env) for s in SCRIPTS for env in ("pendulum", "inverted")]


@pytest.fixture(scope="module")
def e2e_results(tmp_path_factory):
    # Folders are made here, before the threads start: tmp_path_factory is not thread-safe.
    folders = {key: tmp_path_factory.mktemp("e2e-{}-{}-{}".format(*key)) for key in E2E_RUNS}

    def job(script, env_key, repeat):
        cwd = folders[(script, env_key, repeat)]
        return run_script(script, e2e_args(script, env_key), cwd, timeout=400)

    return run_all({key: (lambda key=key: job(*key)) for key in E2E_RUNS})


@pytest.fixture
def e2e_run(request, e2e_results):
    script, env_key = request.param
    run = e2e_results[(script, env_key, 0)]
    assert run.returncode == 0, run.describe()
    assert "Traceback" not in run.stderr, run.describe()
    return run


def indirect_e2e(keys=E2E_KEYS):
    return pytest.mark.parametrize(
        "e2e_run", keys, indirect=True, ids=[f"{s}-{e}" for s, e in keys]
    )


@indirect_e2e()
def test_run_folder_name(e2e_run):
    folder = run_dir(e2e_run)
    env_id = flag_value(e2e_run.args, "--env-id")
    seed = flag_value(e2e_run.args, "--seed")
    m = re.fullmatch(
        rf"{re.escape(env_id)}__{re.escape(e2e_run.script)}__{seed}__(\d+)", folder.name
    )
    assert m, folder.name
    assert int(e2e_run.started) - 1 <= int(m.group(1)) <= e2e_run.finished + 1


@indirect_e2e()
def test_config_json_records_all_args(e2e_run):
    config = json.loads((run_dir(e2e_run) / "config.json").read_text())
    defaults = load(e2e_run.script).Args()
    args = e2e_run.args
    for field in dataclasses.fields(defaults):
        assert field.name in config, field.name
        expected = expected_value(args, field.name, getattr(defaults, field.name))
        assert config[field.name] == expected, (field.name, config[field.name], expected)


@indirect_e2e()
def test_progress_csv(e2e_run):
    columns, rows = read_csv(run_dir(e2e_run) / "progress.csv")
    expected = PROGRESS_COLUMNS | (PER_PROGRESS_COLUMNS if e2e_run.script in PER_SCRIPTS else set())
    assert expected <= set(columns), expected - set(columns)
    assert len(rows) >= 1
    total = int(flag_value(e2e_run.args, "--total-timesteps"))
    learning_starts = int(flag_value(e2e_run.args, "--learning-starts"))
    env_id = flag_value(e2e_run.args, "--env-id")
    max_steps = gym.spec(env_id).max_episode_steps
    step, length = column(rows, "global_step"), column(rows, "episodic_length")
    ret = column(rows, "episodic_return")
    # one row per finished episode, in order: the global step advances by each episode's length
    offset = step - np.cumsum(length)
    assert np.all(offset == offset[0]) and offset[0] in (-1, 0), (step, length)
    assert np.all(length >= 1) and length.sum() <= total
    if env_id == "Pendulum-v1":
        assert np.all(length == max_steps)  # Pendulum only ends by its time limit
        assert np.all((ret <= 0) & (ret >= -max_steps * PENDULUM_MAX_COST)), ret
    else:  # InvertedPendulum: reward 1 for every step but the terminating one
        terminated = length < max_steps
        np.testing.assert_array_equal(ret, np.where(terminated, length - 1, length))
    assert np.all(column(rows, "sps") > 0)
    learning = step > learning_starts
    assert learning.any(), "test design: no episode finished after learning started"
    qf_loss, actor_loss = column(rows, "qf_loss")[learning], column(rows, "actor_loss")[learning]
    assert np.all(np.isfinite(qf_loss) & (qf_loss >= 0)), qf_loss
    assert np.all(np.isfinite(actor_loss)), actor_loss
    if e2e_run.script in PER_SCRIPTS:
        beta0 = expected_value(e2e_run.args, "beta0", PER_DEFAULTS[e2e_run.script]["beta0"])
        beta = column(rows, "beta")
        assert np.all((beta >= beta0) & (beta <= 1)), beta
        assert np.all(np.diff(beta) >= 0), beta
        mean_weight = column(rows, "mean_weight")[learning]
        assert np.all((mean_weight > 0) & (mean_weight <= 1)), mean_weight


@indirect_e2e()
def test_eval_csv(e2e_run):
    columns, rows = read_csv(run_dir(e2e_run) / "eval.csv")
    assert EVAL_COLUMNS <= set(columns), EVAL_COLUMNS - set(columns)
    total = int(flag_value(e2e_run.args, "--total-timesteps"))
    every = int(flag_value(e2e_run.args, "--eval-every"))
    env_id = flag_value(e2e_run.args, "--env-id")
    max_steps = gym.spec(env_id).max_episode_steps
    # a row every `every` steps, and one at the end if the last step is not such a step
    expected = list(range(every, total + 1, every)) + ([total] if total % every else [])
    assert column(rows, "global_step").tolist() == expected
    mean, std = column(rows, "eval_return_mean"), column(rows, "eval_return_std")
    assert np.all(std == 0), std  # --eval-episodes 1: the spread of one return is 0
    if env_id == "Pendulum-v1":
        assert np.all((mean <= 0) & (mean >= -max_steps * PENDULUM_MAX_COST)), mean
    else:
        assert np.all((mean >= 0) & (mean <= max_steps) & (mean == np.round(mean))), mean


def build_networks(module, env_id):
    """The script's Actor and QNetwork for env_id, constructed as the script does."""
    env = module.make_env(env_id, 0)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = module.Actor(obs_dim, env.action_space.low, env.action_space.high)
    qf = module.QNetwork(obs_dim, action_dim)
    env.close()
    return actor, qf


@indirect_e2e([(s, "pendulum") for s in SCRIPTS])
def test_saved_model_loads_into_the_networks(e2e_run):
    state = torch.load(run_dir(e2e_run) / "model.pt", weights_only=True)
    assert set(state) >= {"actor", "qf"}
    actor, qf = build_networks(load(e2e_run.script), flag_value(e2e_run.args, "--env-id"))
    actor.load_state_dict(state["actor"])  # strict: same keys and shapes
    qf.load_state_dict(state["qf"])
    env = gym.make(flag_value(e2e_run.args, "--env-id"))
    env.observation_space.seed(0)
    obs = torch.as_tensor(
        np.stack([env.observation_space.sample() for _ in range(8)]), dtype=torch.float32
    )
    low, high = (
        torch.as_tensor(b, dtype=torch.float32)
        for b in (env.action_space.low, env.action_space.high)
    )
    with torch.no_grad():
        actions = actor(obs)
        q = qf(obs, actions)
    assert torch.all((actions >= low) & (actions <= high))
    assert torch.all(torch.isfinite(q)) and q.reshape(-1).shape == (8,)


@indirect_e2e([(s, "inverted") for s in SCRIPTS])
def test_no_model_without_save_model(e2e_run):
    assert not (run_dir(e2e_run) / "model.pt").exists()


@pytest.mark.parametrize("script", SCRIPTS)
def test_same_seed_same_returns(script, e2e_results):
    first, second = e2e_results[(script, "inverted", 0)], e2e_results[(script, "inverted", 1)]
    for run in (first, second):
        assert run.returncode == 0, run.describe()
    _, rows_a = read_csv(run_dir(first) / "progress.csv")
    _, rows_b = read_csv(run_dir(second) / "progress.csv")
    assert len(rows_a) >= 2, "test design: too few episodes to compare"
    assert [r["episodic_return"] for r in rows_a] == [r["episodic_return"] for r in rows_b]


# --------------------------------------------------------------------------- Ctrl-C

INTERRUPT_ARGS = (
    "--env-id InvertedPendulum-v5 --total-timesteps 1000000 --learning-starts 100"
    " --eval-episodes 1 --no-capture-video --no-save-model --no-cuda --threads 1"
).split()  # a run far too long to finish: only the interrupt ends it
INTERRUPT_AFTER_EPISODES = 3


def interrupt_run(script, cwd):
    """Start a long run, send it SIGINT (what Ctrl-C sends) once it has logged a few episodes."""
    started = time.time()
    with open(cwd / "stdout", "w") as out, open(cwd / "stderr", "w") as err:
        proc = subprocess.Popen(
            [sys.executable, str(script_path(script)), *INTERRUPT_ARGS],
            cwd=cwd, env=subprocess_env(), stdout=out, stderr=err,
        )  # fmt: skip
        try:
            while time.time() - started < 240 and proc.poll() is None:
                logs = list(cwd.glob("runs/*/progress.csv"))
                if logs and len(logs[0].read_text().splitlines()) > INTERRUPT_AFTER_EPISODES:
                    break
                time.sleep(0.2)
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
        finally:
            proc.kill()
    stdout, stderr = (cwd / "stdout").read_text(), (cwd / "stderr").read_text()
    return Run(script, INTERRUPT_ARGS, cwd, proc.returncode, stdout, stderr, started, time.time())


@pytest.fixture(scope="module")
def interrupted_runs(tmp_path_factory):
    folders = {s: tmp_path_factory.mktemp(f"interrupt-{s}") for s in SCRIPTS}
    return run_all({s: (lambda s=s: interrupt_run(s, folders[s])) for s in SCRIPTS})


@pytest.mark.parametrize("script", SCRIPTS)
def test_ctrl_c_ends_the_run_with_one_line_and_keeps_its_logs(script, interrupted_runs):
    run = interrupted_runs[script]
    assert run.returncode == 128 + signal.SIGINT, run.describe()
    assert "Traceback" not in run.stderr, run.describe()
    folder = run_dir(run)
    said = [line for line in run.stderr.splitlines() if "interrupted" in line]
    assert said == [f"interrupted; the logs so far are in {folder.relative_to(run.cwd)}"], said
    assert json.loads((folder / "config.json").read_text())["env_id"] == "InvertedPendulum-v5"
    text = (folder / "progress.csv").read_text()
    assert text.endswith("\n")  # no row cut short
    columns, rows = read_csv(folder / "progress.csv")
    assert len(rows) >= INTERRUPT_AFTER_EPISODES
    assert all(len(row) == len(columns) and None not in row.values() for row in rows)
    assert read_csv(folder / "eval.csv")[0]  # its header, written before the first step


# ----------------------------------------------------------------- truncation vs termination

TINY_ARGS = [
    "--env-id", tiny_env.ENV_ID,
    *"--total-timesteps 60 --learning-starts 20 --batch-size 4 --buffer-size 100".split(),
    *"--eval-every 1000 --eval-episodes 1 --no-capture-video --no-save-model".split(),
]  # fmt: skip


@pytest.fixture(scope="module", params=SCRIPTS)
def tiny_run(request, tmp_path_factory):
    """Run a script in-process on TinyChain-v0; returns the globals it ends with."""
    cwd = tmp_path_factory.mktemp(f"tiny-{request.param}")
    return run_in_process(script_path(request.param), TINY_ARGS, cwd)


def stored_transitions(rb):
    n = len(rb)
    obs = np.asarray(rb.observations[:n], dtype=np.float64)
    actions = np.asarray(rb.actions[:n], dtype=np.float64)
    rewards = np.asarray(rb.rewards, dtype=np.float64).reshape(-1)[:n]
    next_obs = np.asarray(rb.next_observations[:n], dtype=np.float64)
    terminations = np.asarray(rb.terminations).reshape(-1)[:n].astype(bool)
    return obs, actions, rewards, next_obs, terminations


def test_tiny_run_stores_every_step(tiny_run):
    rb = tiny_run["rb"]
    total = int(flag_value(TINY_ARGS, "--total-timesteps"))
    assert len(rb) == total  # buffer larger than the run: nothing overwritten
    obs, _, _, next_obs, _ = stored_transitions(rb)
    episode, t = obs[:, 0], obs[:, 1]
    # consecutive slots: the same episode continues, or a new one starts at t = 0
    ends = next_obs[:-1, 1] == np.array([tiny_env.episode_end_t(int(e)) for e in episode[:-1]])
    continues = ~ends
    np.testing.assert_array_equal(obs[1:][continues], next_obs[:-1][continues])
    assert np.all(t[1:][ends] == 0) and np.all(episode[1:][ends] > episode[:-1][ends])
    assert t[0] == 0


def test_tiny_run_next_observations_are_never_reset_observations(tiny_run):
    obs, actions, rewards, next_obs, _ = stored_transitions(tiny_run["rb"])
    np.testing.assert_array_equal(next_obs[:, 0], obs[:, 0])
    np.testing.assert_array_equal(next_obs[:, 1], obs[:, 1] + 1)
    end_t = np.array([tiny_env.episode_end_t(int(e)) for e in obs[:, 0]])
    assert np.all(next_obs[:, 1] <= end_t)
    # the stored reward belongs to the stored action and next observation
    expected = next_obs[:, 1] + tiny_env.REWARD_ACTION_SCALE * np.clip(actions[:, 0], -1, 1)
    np.testing.assert_allclose(rewards, expected, rtol=1e-6)


def test_tiny_run_terminations_only_at_real_terminations(tiny_run):
    obs, _, _, next_obs, terminations = stored_transitions(tiny_run["rb"])
    even = obs[:, 0] % 2 == 0
    terminal = even & (next_obs[:, 1] == tiny_env.TERMINATE_AT)
    truncated = ~even & (next_obs[:, 1] == tiny_env.MAX_EPISODE_STEPS)
    assert terminal.sum() >= 2 and truncated.sum() >= 2, "test design: too few episode ends"
    np.testing.assert_array_equal(terminations, terminal)
    assert not terminations[truncated].any()


# --------------------------------------------------------------------------- the networks


def assert_uniform_init(tensor, bound):
    """Drawn from U(-bound, bound): inside it, and out towards both ends. The weights here hold at
    least 48 numbers: all of them inside half the bound has probability 0.5^48."""
    values = tensor.detach().reshape(-1)
    assert values.abs().max() <= bound, (values.abs().max(), bound)
    assert values.max() > 0.5 * bound and values.min() < -0.5 * bound, (values, bound)


def assert_networks(actor, qf, obs_dim, action_dim, hidden, action_layer, output_init):
    layers = [actor.fc1, actor.fc2, actor.fc_mu, qf.fc1, qf.fc2, qf.fc_q]
    shapes = [(layer.in_features, layer.out_features) for layer in layers]
    action_in = [action_dim if action_layer == layer else 0 for layer in (1, 2)]
    assert shapes == [
        (obs_dim, hidden[0]), (hidden[0], hidden[1]), (hidden[1], action_dim),
        (obs_dim + action_in[0], hidden[0]), (hidden[0] + action_in[1], hidden[1]), (hidden[1], 1),
    ]  # fmt: skip
    for layer in layers:  # hidden layers: U(+-1/sqrt(fan_in)), as in Lillicrap et al.
        bound = output_init if layer in (actor.fc_mu, qf.fc_q) else 1 / math.sqrt(layer.in_features)
        assert_uniform_init(layer.weight, bound)
        assert layer.bias.abs().max() <= bound  # the output biases are too few to test the spread


@pytest.mark.parametrize("script", SCRIPTS)
def test_default_networks_are_the_papers(script):
    torch.manual_seed(0)
    module = load(script)
    actor = module.Actor(11, -np.ones(3), np.ones(3))
    qf = module.QNetwork(11, 3)
    assert_networks(actor, qf, 11, 3, (400, 300), 2, 3e-3)


def critic_by_hand(qf, obs, action):
    """Q(s, a) from the critic's weights, with the action where qf.action_layer says."""
    relu = torch.relu
    if qf.action_layer == 1:
        h1 = relu(torch.cat([obs, action], 1) @ qf.fc1.weight.T + qf.fc1.bias)
        h2 = relu(h1 @ qf.fc2.weight.T + qf.fc2.bias)
    else:
        h1 = relu(obs @ qf.fc1.weight.T + qf.fc1.bias)
        h2 = relu(torch.cat([h1, action], 1) @ qf.fc2.weight.T + qf.fc2.bias)
    return (h2 @ qf.fc_q.weight.T + qf.fc_q.bias).squeeze(1)


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("action_layer", [1, 2])
def test_critic_takes_the_action_at_its_layer(script, action_layer):
    torch.manual_seed(1)
    qf = load(script).QNetwork(5, 2, (48, 64), action_layer, 0.5)
    obs, action = torch.randn(7, 5), torch.randn(7, 2)
    with torch.no_grad():
        q = qf(obs, action)
        torch.testing.assert_close(q, critic_by_hand(qf, obs, action))
        assert not torch.allclose(q, qf(obs, -action))  # the action counts


ARCHITECTURE = "--hidden-1 48 --hidden-2 64 --critic-action-layer 1 --output-init 0.2".split()


@pytest.fixture(scope="module", params=SCRIPTS)
def untrained_run(request, tmp_path_factory):
    """A run that ends before its first update, with the flags that shape the networks: its
    networks are as main built them."""
    cwd = tmp_path_factory.mktemp(f"untrained-{request.param}")
    args = [*TINY_ARGS, "--total-timesteps", "10", *ARCHITECTURE]
    return run_in_process(script_path(request.param), args, cwd)


def test_flags_shape_the_networks(untrained_run):
    obs_dim, action_dim = untrained_run["obs_dim"], untrained_run["action_dim"]
    assert_networks(
        untrained_run["actor"], untrained_run["qf"], obs_dim, action_dim, (48, 64), 1, 0.2
    )
    # the targets start as copies of the networks
    for online, target in [("actor", "actor_target"), ("qf", "qf_target")]:
        for a, b in zip(untrained_run[online].parameters(), untrained_run[target].parameters()):
            torch.testing.assert_close(a, b, rtol=0, atol=0)


# --------------------------------------------------------------------------- faults during a run

FAULT_ARGS = (
    "--total-timesteps 120 --learning-starts 64 --eval-every 1000 --eval-episodes 1"
    " --no-capture-video --no-save-model --threads 1"
).split()
# env (tests/faulty_envs.py) -> (the step that goes wrong, what the run's one line says of it)
RUN_FAULTS = {
    "NaNReward-v0": (faulty_envs.FAULT_AT, "reward is nan"),
    "NaNObservation-v0": (faulty_envs.FAULT_AT, "observation is nan"),
    "HugeReward-v0": (64, "qf_loss is inf"),  # the first update: HUGE^2 overflows float32
}


def said(stderr):
    """The lines of stderr that are not the progress bar (tqdm redraws it with carriage returns)."""
    pieces = re.split(r"[\r\n]", stderr)
    return [p for p in pieces if p.strip() and not re.search(r"\d+%\||step/s\]|s/step\]", p)]


@pytest.fixture(scope="module")
def fault_results(tmp_path_factory):
    jobs = {
        (s, env): (
            s,
            [*FAULT_ARGS, "--env-id", f"faulty_envs:{env}"],
            tmp_path_factory.mktemp(f"fault-{s}-{env}"),
        )
        for s in SCRIPTS
        for env in RUN_FAULTS
    }
    return run_scripts_forked(jobs)


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("env", RUN_FAULTS)
def test_the_first_non_finite_value_ends_the_run_with_one_line(script, env, fault_results):
    """A NaN reward or observation, or a loss that overflows: exit 1, one line naming it and the
    step, and the logs so far whole (the PER scripts no longer stop in the priority structure)."""
    run = fault_results[(script, env)]
    assert run.returncode == 1, run.describe()
    assert "Traceback" not in run.stderr and "priorities" not in run.stderr, run.describe()
    folder, (step, what) = run_dir(run), RUN_FAULTS[env]
    assert said(run.stderr) == [
        f"{what} at step {step}; the logs so far are in {folder.relative_to(run.cwd)}"
    ], run.describe()
    for name in ("progress.csv", "eval.csv"):
        text = (folder / name).read_text()
        assert text.endswith("\n"), name
        columns, rows = read_csv(folder / name)
        assert all(None not in row.values() and len(row) == len(columns) for row in rows)
    _, rows = read_csv(folder / "progress.csv")  # the episodes that ended before the fault
    episode = faulty_envs.EPISODE_STEPS
    assert [int(r["global_step"]) for r in rows] == list(range(episode, step, episode))


@pytest.mark.parametrize("script", SCRIPTS)
def test_an_env_without_render_mode_trains(script, tmp_path):
    """gymnasium passes render_mode=None to a constructor only if asked: the scripts ask only
    when they record."""
    run = run_scripts_forked(
        {0: (script, [*FAULT_ARGS, "--env-id", "faulty_envs:NoRenderMode-v0"], tmp_path / "run")}
    )[0]
    assert run.returncode == 0, run.describe()
    assert len(read_csv(run_dir(run) / "eval.csv")[1]) == 1


# --------------------------------------------------------------------------- the run folder


@pytest.mark.parametrize("script", SCRIPTS)
def test_runs_dir_that_is_a_file_is_bad_input(script, tmp_path):
    cwd = tmp_path / "run"
    cwd.mkdir()
    (cwd / "runs").write_text("not a folder")
    run = run_scripts_forked({0: (script, BAD_BASE, cwd)})[0]
    assert run.returncode == 2, run.describe()
    assert run.stderr.splitlines() == [f"{script}.py: error: --runs-dir runs: not a folder"]
    assert (cwd / "runs").read_text() == "not a folder" and sorted(os.listdir(cwd)) == ["runs"]


def test_two_runs_in_one_second_get_two_folders(tmp_path):
    """The folders of this second and of the next ten minutes already exist, as if other runs
    of the same script, task and seed had started then: the run takes the first free second and
    leaves the others as they were."""
    now, span = int(time.time()), 600
    taken = [tmp_path / "runs" / f"Pendulum-v1__{UNIFORM}__1__{t}" for t in range(now, now + span)]
    for folder in taken:
        folder.mkdir(parents=True)
    run = run_scripts_forked({0: (UNIFORM, BAD_BASE, tmp_path)})[0]
    assert run.finished < now + span, "test design: the run started after the taken seconds"
    assert run.returncode == 0, run.describe()
    new = [p for p in (tmp_path / "runs").iterdir() if p not in taken]
    assert len(new) == 1 and int(new[0].name.rsplit("__", 1)[1]) == now + span, new
    assert (new[0] / "config.json").exists() and all(not any(p.iterdir()) for p in taken)


def run_failing_in_process(script, args, cwd, capsys):
    """run_in_process, expecting SystemExit: returns (its code, the lines on stderr)."""
    with pytest.raises(SystemExit) as exit_info:
        run_in_process(script_path(script), args, cwd)
    return exit_info.value.code, said(capsys.readouterr().err)


@pytest.mark.parametrize(
    "where,error",
    [
        ("mkdir", PermissionError(13, "Permission denied")),
        ("config", OSError(28, "No space left on device")),
    ],
)
def test_unwritable_or_full_runs_dir_is_one_line_and_leaves_no_run_folder(
    where, error, tmp_path, monkeypatch, capsys
):
    """What a read-only folder or a full disk raises (injected: the tests may run as root)."""
    real_mkdir, real_dump = os.mkdir, json.dump

    def mkdir(path, *a, **k):
        if where == "mkdir" and "__ddpg_uniform__" in str(path):
            raise error
        return real_mkdir(path, *a, **k)

    def dump(obj, f, *a, **k):
        if where == "config" and "env_id" in obj:
            raise error
        return real_dump(obj, f, *a, **k)

    monkeypatch.setattr(os, "mkdir", mkdir)
    monkeypatch.setattr(json, "dump", dump)
    code, lines = run_failing_in_process(UNIFORM, BAD_BASE, tmp_path, capsys)
    assert code == 2
    assert lines == [f"{UNIFORM}.py: error: --runs-dir runs: {error.strerror}"]
    assert not (tmp_path / "runs").exists() or list((tmp_path / "runs").iterdir()) == []


def test_a_full_disk_during_the_run_ends_it_with_one_line_and_whole_logs(
    tmp_path, monkeypatch, capsys
):
    """The third row of progress.csv finds the disk full after half of it is written."""
    import builtins

    real_open, rows = builtins.open, []

    class HalfFull:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def tell(self):
            return self.f.tell()

        def write(self, text):
            self.f.write(text[: len(text) // 2])
            self.f.flush()
            raise OSError(28, "No space left on device")

    def fake_open(path, mode="r", *a, **k):
        f = real_open(path, mode, *a, **k)
        if str(path).endswith("progress.csv") and "a" in mode:
            rows.append(path)
            if len(rows) == 4:  # the header, two rows, then the disk is full
                return HalfFull(f)
        return f

    monkeypatch.setattr(builtins, "open", fake_open)
    args = [*BAD_BASE, "--total-timesteps", "1000"]
    code, lines = run_failing_in_process(UNIFORM, args, tmp_path, capsys)
    (folder,) = (tmp_path / "runs").iterdir()
    progress = folder / "progress.csv"
    assert code == 1
    assert lines == [
        f"cannot write {Path('runs') / folder.name / 'progress.csv'}: No space left on device;"
        f" the logs so far are in {Path('runs') / folder.name}"
    ]
    text = progress.read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 3  # the header and two whole rows


def test_config_json_records_a_runs_dir_inside_the_repository_relative_to_it():
    module = load(UNIFORM)
    inside = module.config(module.Args(runs_dir=str(REPO / "sweep" / "runs")))
    assert inside["runs_dir"] == os.path.join("sweep", "runs")
    outside = module.config(module.Args(runs_dir="/nowhere/runs"))
    assert outside["runs_dir"] == "/nowhere/runs"


# --------------------------------------------------------------------------- signals


def wait_until(condition, timeout, proc):
    """Poll condition() until it holds, the process ends or timeout seconds pass."""
    started = time.time()
    while time.time() - started < timeout and proc.poll() is None and not condition():
        time.sleep(0.02)
    return condition()


def signalled_run(script, args, cwd, signum, ready, env=None):
    """Start the script, send it signum once ready(proc) holds; the Run, and how long it took
    to end after the signal."""
    cwd.mkdir(parents=True, exist_ok=True)
    with (
        open(cwd.parent / f"{cwd.name}.out", "w") as out,
        open(cwd.parent / f"{cwd.name}.err", "w") as err,
    ):
        proc = subprocess.Popen(
            [sys.executable, str(script_path(script)), *args],
            cwd=cwd, env=env or subprocess_env(), stdout=out, stderr=err,
        )  # fmt: skip
        try:
            assert wait_until(lambda: ready(proc), 300, proc), "test design: never ready"
            sent = time.time()
            proc.send_signal(signum)
            proc.wait(timeout=120)
            took = time.time() - sent
        finally:
            proc.kill()
    out, err = ((cwd.parent / f"{cwd.name}.{x}").read_text() for x in ("out", "err"))
    return Run(script, args, cwd, proc.returncode, out, err, sent, time.time()), took


def mapped(proc, library):
    """Whether the process has loaded a shared library whose path contains `library`."""
    try:
        return library in Path(f"/proc/{proc.pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux's /proc")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_the_imports_is_one_line(signum, tmp_path):
    """numpy is loaded first (by gymnasium), torch takes seconds after it: the signal lands
    inside the imports."""
    run, took = signalled_run(
        UNIFORM, BAD_BASE, tmp_path / "run", signum, lambda p: mapped(p, "_multiarray_umath")
    )
    assert run.returncode == 128 + signum, run.describe()
    word = "interrupted" if signum == signal.SIGINT else "terminated"
    assert run.stderr.splitlines() == [word], run.describe()
    assert took < 10 and not (run.cwd / "runs").exists()


@pytest.mark.parametrize("script", PER_SCRIPTS)
def test_ctrl_c_while_numba_compiles_ends_the_run(script, tmp_path):
    """On an empty numba cache the priority structures compile for seconds after the run
    starts; Ctrl-C then must end the run, not vanish in the compiler."""
    cache = tmp_path / "numba-cache"
    env = subprocess_env() | {"NUMBA_CACHE_DIR": str(cache)}
    args = [*BAD_BASE, "--total-timesteps", "2000"]  # minutes if the signal were lost

    def compiling(proc):  # the first compiled function is in the cache, the others still to come
        return any(cache.rglob("*.nbi"))

    run, took = signalled_run(script, args, tmp_path / "run", signal.SIGINT, compiling, env)
    assert run.returncode == 130, run.describe()
    folder = run_dir(run)
    assert said(run.stderr) == [
        f"interrupted; the logs so far are in {folder.relative_to(run.cwd)}"
    ]
    assert took < 30, took
    # It ended long before its evaluation at step 1000 (rank-based PER compiles while it builds
    # its buffer, before the logs are made).
    eval_csv = folder / "eval.csv"
    assert not eval_csv.exists() or read_csv(eval_csv)[1] == []


def test_sigterm_ends_the_run_with_one_line(tmp_path):
    def logging(proc):
        logs = list((tmp_path / "run").glob("runs/*/progress.csv"))
        return bool(logs) and len(logs[0].read_text().splitlines()) > 2

    run, _ = signalled_run(UNIFORM, INTERRUPT_ARGS, tmp_path / "run", signal.SIGTERM, logging)
    assert run.returncode == 128 + signal.SIGTERM, run.describe()
    folder = run_dir(run)
    assert said(run.stderr) == [f"terminated; the logs so far are in {folder.relative_to(run.cwd)}"]
    assert (folder / "progress.csv").read_text().endswith("\n")


# --------------------------------------------------------------------------- --cuda, files


def test_cuda_deterministic_sets_the_cublas_workspace_before_cuda_starts(tmp_path, monkeypatch):
    """With --cuda and --torch-deterministic, CUBLAS_WORKSPACE_CONFIG must be set before the
    first CUDA call, or deterministic cuBLAS raises at the first matrix product on the GPU. A
    stand-in for torch.cuda.is_available records the environment when it is called (and says
    no, so the run goes on on the CPU)."""
    seen = []

    def is_available():
        seen.append(os.environ.get("CUBLAS_WORKSPACE_CONFIG"))
        return False

    monkeypatch.setattr(torch.cuda, "is_available", is_available)
    before = os.environ.pop("CUBLAS_WORKSPACE_CONFIG", None)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    try:
        run_in_process(
            script_path(UNIFORM), [*TINY_ARGS, "--total-timesteps", "5", "--cuda"], tmp_path / "a"
        )
        assert seen == [":4096:8"]
        os.environ.pop("CUBLAS_WORKSPACE_CONFIG")
        args = [*TINY_ARGS, "--total-timesteps", "5", "--cuda", "--no-torch-deterministic"]
        run_in_process(script_path(UNIFORM), args, tmp_path / "b")
        assert seen == [":4096:8", None]  # only determinism needs it
    finally:
        os.environ.pop("CUBLAS_WORKSPACE_CONFIG", None)
        if before is not None:
            os.environ["CUBLAS_WORKSPACE_CONFIG"] = before


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_logs_are_closed(script, tmp_path):
    """No file of the run is left open: no ResourceWarning when its globals are collected."""
    import gc
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        namespace = run_in_process(
            script_path(script), [*TINY_ARGS, "--total-timesteps", "30"], tmp_path
        )
        assert (Path(tmp_path) / namespace["run_dir"] / "replay_counts.csv").exists()
        del namespace
        gc.collect()
    unclosed = [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)]
    assert unclosed == []


# --------------------------------------------------------------------------- the scripts as text


@pytest.mark.parametrize("script", SCRIPTS)
def test_each_script_starts_with_its_docstring(script):
    text = script_path(script).read_text()
    assert text.startswith('"""'), text.splitlines()[0]
    assert load(script).__doc__.split("\n\n")[0].strip()


def markdown_anchors(path):
    """The anchors GitHub makes of a markdown file's headings."""
    anchors = set()
    for line in path.read_text().splitlines():
        if m := re.match(r"#+ (.*)", line):
            slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
            anchors.add(slug)
    return anchors


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_document_the_scripts_point_at_exists(script):
    """A comment or docstring that sends the reader elsewhere names a file (and section) that
    is there: no "(README, Speed)" for a section that moved."""
    text = script_path(script).read_text()
    assert not re.search(r"README, [A-Z]", text)
    references = re.findall(r"([\w/]+\.md)(#[\w-]+)?", text)
    assert references, "test design: the scripts link their documents"
    for name, anchor in references:
        assert (REPO / name).is_file(), name
        if anchor:
            assert anchor[1:] in markdown_anchors(REPO / name), (name, anchor)


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_set_up_defines_no_function(script):
    """The main block reads top to bottom: its helpers are plain functions above it."""
    import ast

    tree = ast.parse(script_path(script).read_text())
    mains = [n for n in tree.body if isinstance(n, ast.If) and "__main__" in ast.unparse(n.test)]
    main = mains[-1]  # the first one only sets the signal handlers of the imports
    assert not [n for n in ast.walk(main) if isinstance(n, (ast.FunctionDef, ast.Lambda))]
