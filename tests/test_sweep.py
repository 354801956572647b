"""Tests of the sweep runner, sweep/sweep.py (`python -m sweep`).

* the grid: expansion order, seed specs, the paper preset, how a run is recognised in config.json
* --print-commands: one command per run, nothing written
* bad input: exit code 2, one line on stderr, nothing written
* real runs, each 200 steps of Pendulum-v1, in a throwaway git repository that holds copies of the
  runner and of ddpg_uniform.py: a sweep where some runs fail (CartPole-v1's actions are discrete),
  --commit, the provenance in config.json, resume, a Slurm array task, submitit's local executor
"""

import csv
import importlib.metadata
import json
import os
import shlex
import shutil
import subprocess
import sys
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from plots import cli, provenance
from plots import run_folders as analysis_runs
from sweep import sweep

REPO = Path(__file__).resolve().parent.parent

TINY = ["--learning-starts", "100", "--eval-every", "100", "--eval-episodes", "1"]
GRID = ["--scripts", "ddpg_uniform", "--env-ids", "Pendulum-v1", "--total-timesteps", "200"]
ENV = dict(os.environ, OMP_NUM_THREADS="1")


def git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip


def make_repo(path):
    """A git repository with the runner, the analysis it reads runs with, and ddpg_uniform.py as
    they are now, committed."""
    (path / "sweep").mkdir(parents=True)
    shutil.copytree(REPO / "plots", path / "plots", ignore=shutil.ignore_patterns("__pycache__"))
    sweep_files = ["sweep.py", "__init__.py", "__main__.py", "slurm.sbatch"]
    for name in ["ddpg_uniform.py", ".gitignore", *(f"sweep/{f}" for f in sweep_files)]:
        shutil.copy(REPO / name, path / name)
    git(path, "init", "-q")
    git(path, "config", "user.name", "test")
    git(path, "config", "user.email", "test@example.com")
    git(path, "add", ".")
    git(path, "commit", "-q", "-m", "start")
    return path


def run_sweep(repo, out, *args, env=ENV):
    command = [sys.executable, "-m", "sweep", "--out", str(out), *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, cwd=repo)


def run_folders(out, prefix=""):
    return sorted(p for p in out.iterdir() if p.name.startswith(prefix) and "__" in p.name)


def last_step(folder):
    with open(folder / "eval.csv") as f:
        return int(list(csv.DictReader(f))[-1]["global_step"])


def config(folder):
    return json.loads((folder / "config.json").read_text())


# ---------------------------------------------------------------------- the grid


def test_expand_goes_seed_by_seed_then_task_then_script():
    runs = sweep.expand(["a", "b"], ["E1", "E2"], [1, 2], 100, ["--x", "1"])
    order = [(run.seed, run.env_id, run.script) for run in runs]
    assert order == [(s, e, x) for s in [1, 2] for e in ["E1", "E2"] for x in ["a", "b"]]
    assert runs[0].args == ["--env-id", "E1", "--seed", "1", "--total-timesteps", "100",
                            "--x", "1", "--threads", "1"]  # fmt: skip


def test_parse_seeds():
    assert cli.parse_seeds(["1-3", "7"]) == [1, 2, 3, 7]
    assert cli.parse_seeds(["0"]) == [0]


def test_paper_preset():
    runs = sweep.preset_runs("paper")
    pendulum, mujoco = runs[:60], runs[60:]
    assert len(runs) == 105 and len(set(runs)) == 105
    assert {run.env_id for run in pendulum} == {"InvertedPendulum-v5", "InvertedDoublePendulum-v5"}
    assert {run.env_id for run in mujoco} == {"Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"}
    for group, seeds, steps, every in [
        (pendulum, 10, 50_000, "1000"),
        (mujoco, 5, 300_000, "5000"),
    ]:
        assert {run.seed for run in group} == set(range(1, seeds + 1))
        assert {(run.total_timesteps, run.extra) for run in group} == {(steps, ("--eval-every", every))}  # fmt: skip
        assert [run.seed for run in group] == sorted(run.seed for run in group)  # seed by seed
        assert {run.script for run in group[:3]} == set(sweep.SCRIPTS)  # all scripts of a seed


def fake_config(args, **values):
    return {"env_id": "Pendulum-v1", "seed": 1, "total_timesteps": 200, "threads": 1,
            "eval_every": 100, "save_model": False, "provenance": {"args": args}} | values  # fmt: skip


@pytest.mark.parametrize(
    "recorded, values, same",
    [
        (["--eval-every", "100"], {}, True),
        (["--eval-every=100"], {}, True),  # spelled otherwise, same values
        (["--eval-every", "100"], {"eval_every": 200}, False),  # config.json says otherwise
        ([], {}, False),  # the requested --eval-every was not asked of that run
        (["--eval-every", "100", "--buffer-size", "10"], {"buffer_size": 10}, False),  # other flags
    ],
)
def test_same_run(recorded, values, same):
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ("--eval-every", "100"))
    base = ["--env-id", "Pendulum-v1", "--seed", "1", "--total-timesteps", "200"]
    cfg = fake_config(base + recorded + ["--threads", "1"], **values)
    assert sweep.same_run(cfg, run) is same
    assert sweep.same_run({k: v for k, v in cfg.items() if k != "provenance"}, run) is False


def test_project_files_follow_the_imports():
    assert provenance.project_files("ddpg_uniform") == ["ddpg_uniform.py"]
    for script in ["ddpg_per_proportional", "ddpg_per_rank"]:
        assert provenance.project_files(script) == [f"{script}.py", "sumtree.py"]


def test_an_uncommitted_sumtree_makes_a_per_run_dirty(tmp_path, monkeypatch):
    repo = make_repo(tmp_path / "repo")
    for name in ["ddpg_per_rank.py", "sumtree.py"]:
        shutil.copy(REPO / name, repo / name)
    git(repo, "add", ".")
    git(repo, "commit", "-q", "-m", "PER")
    monkeypatch.setattr(provenance, "ROOT", repo)
    clean = sweep.script_version("ddpg_per_rank")
    assert clean["dirty"] == [] and clean["script_dirty"] is False
    assert clean["files"]["sumtree.py"] == git(repo, "rev-parse", "HEAD:sumtree.py")
    (repo / "sumtree.py").write_text((repo / "sumtree.py").read_text() + "# changed\n")
    changed = sweep.script_version("ddpg_per_rank")
    assert changed["dirty"] == ["sumtree.py"] and changed["script_dirty"] is False
    assert changed["files"]["sumtree.py"] == git(repo, "hash-object", "sumtree.py")
    assert analysis_runs.provenance_refusal(changed) and not analysis_runs.provenance_refusal(clean)
    assert sweep.uncommitted_files([sweep.Run("ddpg_per_rank", "E", 1, 1)]) == ["sumtree.py"]
    assert sweep.uncommitted_files([sweep.Run("ddpg_uniform", "E", 1, 1)]) == []


def test_same_run_boolean_flags():
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ("--save-model",))
    args = run.args
    assert sweep.same_run(fake_config(args, save_model=True), run)
    assert not sweep.same_run(fake_config(args, save_model=False), run)
    off = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ("--no-save-model",))
    assert sweep.same_run(fake_config(off.args), off)


def finished_run(out, name, env_id, sps, total=200, provenance=True, last=None, cpu=None):
    """A run folder in out (its unix time the letter `name`'s code) whose progress.csv ends at
    the given steps per second."""
    folder = out / f"{env_id}__ddpg_uniform__1__{ord(name)}"
    folder.mkdir(parents=True)
    config = {"env_id": env_id, "total_timesteps": total}
    config |= (
        {"provenance": {"script_dirty": False} | ({"cpu": cpu} if cpu else {})}
        if provenance
        else {}
    )
    (folder / "config.json").write_text(json.dumps(config))
    last = total if last is None else last
    (folder / "eval.csv").write_text(f"global_step,eval_return_mean\n{last},1.0\n")
    (folder / "progress.csv").write_text(f"global_step,sps\n10,{sps * 3}\n{total - 5},{sps}\n")


def test_expected_seconds_from_the_slowest_finished_run_of_the_task(tmp_path):
    out = tmp_path / "out"
    hopper = sweep.Run("ddpg_uniform", "Hopper-v5", 1, 3000, ())
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(out)) is None  # no folder at all
    finished_run(out, "a", "Pendulum-v1", sps=20)
    finished_run(out, "b", "Pendulum-v1", sps=10)  # the slowest
    finished_run(out, "c", "Hopper-v5", sps=1, provenance=False)  # not a sweep's finished run
    finished_run(out, "d", "Hopper-v5", sps=1, last=100)  # cut short
    (out / sweep.RUNNING).mkdir()
    assert (
        sweep.expected_seconds(hopper, sweep.finished_speeds(out)) == 300
    )  # no Hopper run: the slowest of any task
    finished_run(out, "e", "Hopper-v5", sps=100)
    finished_run(out, "f", "Hopper-v5", sps=50)
    assert (
        sweep.expected_seconds(hopper, sweep.finished_speeds(out)) == 60
    )  # 3000 steps at Hopper's slowest, 50
    pendulum = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 500, ())
    assert sweep.expected_seconds(pendulum, sweep.finished_speeds(out)) == 50


def test_expected_seconds_goes_by_the_latest_finished_runs_only(tmp_path):
    hopper = sweep.Run("ddpg_uniform", "Hopper-v5", 1, 3000, ())
    finished_run(tmp_path, "a", "Hopper-v5", sps=10)  # slowed once, by a load since gone
    finished_run(tmp_path, "e", "Hopper-v5", sps=60)  # started after the ones below
    finished_run(tmp_path, "b", "Hopper-v5", sps=100)
    finished_run(tmp_path, "c", "Hopper-v5", sps=75)
    assert sweep.RECENT == 3
    # the latest three are b, c and e (a run's unix time is its letter's code): 3000 steps at 60
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(tmp_path)) == 50
    finished_run(tmp_path, "f", "Hopper-v5", sps=100)
    finished_run(tmp_path, "g", "Hopper-v5", sps=100)
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(tmp_path)) == 50  # e f g: 60
    finished_run(tmp_path, "h", "Hopper-v5", sps=100)
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(tmp_path)) == 30  # f g h: 100


def test_expected_seconds_prefers_the_runs_on_this_cpu(monkeypatch, tmp_path):
    monkeypatch.setattr(sweep, "cpu_model", lambda: "This CPU")
    hopper = sweep.Run("ddpg_uniform", "Hopper-v5", 1, 3000, ())
    finished_run(tmp_path, "a", "Hopper-v5", sps=100, cpu="Faster CPU")
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(tmp_path)) == 30
    finished_run(tmp_path, "b", "Pendulum-v1", sps=60, cpu="This CPU")
    finished_run(tmp_path, "c", "Pendulum-v1", sps=20, cpu="Faster CPU")
    # no Hopper run here: this CPU's slowest of any task, not another CPU's Hopper speed
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(tmp_path)) == 50
    finished_run(tmp_path, "d", "Hopper-v5", sps=75, cpu="This CPU")
    assert sweep.expected_seconds(hopper, sweep.finished_speeds(tmp_path)) == 40


def test_run_local_starts_only_the_runs_that_end_before_the_deadline(monkeypatch, tmp_path):
    runs = [sweep.Run("ddpg_uniform", env, 1, 100, ()) for env in ["Long", "Short", "New", "Mid"]]
    seconds = {"Long": 3600, "Short": 60, "New": None, "Mid": 2000}
    started, notes = [], []

    class Done:  # a launch whose process has ended
        def __init__(self, run):
            self.run, self.proc = run, self

        def poll(self):
            return 0

    monkeypatch.setattr(sweep, "expected_seconds", lambda run, speeds: seconds[run.env_id])
    monkeypatch.setattr(
        sweep, "start", lambda run, out, dirty: started.append(run.env_id) or Done(run)
    )
    monkeypatch.setattr(sweep, "finish", lambda launch, commit: sweep.Result(launch.run, "", None))
    reported = []
    deadline = sweep.time.time() + 1800
    later = sweep.run_local(runs, tmp_path, 2, False, reported.append, deadline, notes.append)
    assert started == ["Short", "New"]  # New: no finished run to estimate it by, so it starts
    assert [run.env_id for run in later] == ["Long", "Mid"]
    assert [result.run.env_id for result in reported] == ["Short", "New"]
    assert len(notes) == 1 and notes[0].startswith("not started: Long__ddpg_uniform__1: about 60 min, 3")  # fmt: skip
    started.clear()
    assert sweep.run_local(runs, tmp_path, 2, False, reported.append) == []  # no deadline
    assert started == ["Long", "Short", "New", "Mid"]


# ---------------------------------------------------------- commands and bad input


def test_print_commands_into_a_closed_pipe_is_no_error(tmp_path):
    # 2,000 lines, more than a pipe holds: the runner is still writing when the reader stops
    command = [sys.executable, "-m", "sweep", *GRID, "--seeds", "1-2000",
               "--out", str(tmp_path / "out"), "--print-commands"]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=REPO)  # fmt: skip
    first = proc.stdout.readline()
    proc.stdout.close()  # as `| head -1` does
    assert proc.wait(timeout=120) == 0 and first.startswith(f"cd {REPO} && ".encode())
    assert proc.stderr.read() == b""


def test_print_commands(tmp_path):
    out = tmp_path / "out"
    proc = run_sweep(REPO, out, "--preset", "paper", "--commit", "--print-commands")
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0 and len(lines) == 105 and not out.exists()
    words = shlex.split(lines[0])
    assert words[:6] == ["cd", str(REPO), "&&", sys.executable, "-m", "sweep"]
    assert words[6:] == ["--out", str(out), "--scripts", "ddpg_uniform", "--env-ids",
                         "InvertedPendulum-v5", "--seeds", "1", "--total-timesteps", "50000",
                         "--commit", "--", "--eval-every", "1000"]  # fmt: skip
    assert "Hopper-v5" in lines[60] and "300000" in lines[60]


ONE = ["--env-ids", "Pendulum-v1", "--seeds", "1"]
BAD_INPUT = {
    "unknown script": ONE + ["--total-timesteps", "100", "--scripts", "ddpg_foo"],
    "seeds not a number": ONE[:3] + ["1-x", "--total-timesteps", "100"],
    "seeds range backwards": ONE[:3] + ["3-1", "--total-timesteps", "100"],
    "seed given twice": ONE + ["1-2", "--total-timesteps", "100"],
    "unknown env": ["--env-ids", "NoSuchEnv-v0", "--seeds", "1", "--total-timesteps", "100"],
    "no seeds": ONE[:2] + ["--total-timesteps", "100"],
    "no steps": ONE,
    "zero steps": ONE + ["--total-timesteps", "0"],
    "workers 0": ONE + ["--total-timesteps", "100", "--workers", "0"],
    "unknown option": ONE + ["--total-timesteps", "100", "--bogus"],
    "reserved flag": ONE + ["--total-timesteps", "100", "--", "--seed", "3"],
    "not a flag": ONE + ["--total-timesteps", "100", "--", "foo"],
    "preset and grid": ["--preset", "paper", "--seeds", "1"],
    "preset and flags": ["--preset", "paper", "--", "--eval-every", "10"],
    "hours 0": ONE + ["--total-timesteps", "100", "--hours", "0"],
    "hours nan": ONE + ["--total-timesteps", "100", "--hours", "nan"],
    "hours with submitit": ONE + ["--total-timesteps", "100", "--hours", "1", "--submitit"],
    "abbreviated flag": ONE + ["--total-timesteps", "100", "--", "--eval-ev", "5"],
    "flag of another script": ONE
    + ["--total-timesteps", "100", "--scripts", "ddpg_uniform", "--", "--alpha", "0.5"],
    "value of the wrong type": ONE + ["--total-timesteps", "100", "--", "--batch-size", "0.5"],
    "switch given a value": ONE + ["--total-timesteps", "100", "--", "--save-model", "no"],
    "preset with an unknown script": ["--preset", "quick", "--scripts", "ddpg_foo"],
}


@pytest.mark.parametrize("case", BAD_INPUT)
def test_bad_input_exits_2_with_one_line(case, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--out", str(out), *BAD_INPUT[case]])
    captured = capsys.readouterr()
    assert exit_info.value.code == 2
    assert captured.out == "" and captured.err.startswith("sweep: error: ")
    assert captured.err.count("\n") == 1 and not out.exists()


def test_bad_input_as_a_program(tmp_path):
    proc = run_sweep(REPO, tmp_path / "out", *ONE[:3], "x", "--total-timesteps", "100")
    assert proc.returncode == 2 and proc.stdout == "" and not (tmp_path / "out").exists()
    assert proc.stderr.startswith("sweep: error: --seeds") and proc.stderr.count("\n") == 1


# ------------------------------------------------------------------------ real runs


def slurm_task(repo, task_id, *options):
    """What a Slurm array task does: line task_id of the printed commands, via slurm.sbatch."""
    out, commands = repo / "sweep" / "runs", repo / f"commands-{task_id}.txt"
    proc = run_sweep(repo, out, *GRID, "--seeds", "1-3", *options, "--print-commands", "--", *TINY)
    commands.write_text(proc.stdout)
    env = ENV | {"SLURM_ARRAY_TASK_ID": str(task_id)}
    command = ["bash", str(repo / "sweep" / "slurm.sbatch"), str(commands)]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    """Three sweeps side by side (two repositories, made before the threads start):

    * first: CartPole-v1 seed 1 fails, then Pendulum-v1 seed 1 finishes; with --commit, and with
      someone else's change staged in the same repository;
    * slurm: the Slurm array task 2 of three, with ddpg_uniform.py changed and not committed,
      and --allow-dirty; refused: task 3 of the same array without it;
    * submitit: one run through submitit's local executor.
    """
    repo = make_repo(tmp_path_factory.mktemp("repo"))
    (repo / "notes.txt").write_text("someone else's work\n")
    git(repo, "add", "notes.txt")
    dirty = make_repo(tmp_path_factory.mktemp("dirty"))
    script = dirty / "ddpg_uniform.py"
    script.write_text(script.read_text() + "# a change not committed\n")
    first = GRID[:3] + ["CartPole-v1", "Pendulum-v1", "--seeds", "1"] + GRID[4:]
    jobs = {
        "first": lambda: run_sweep(repo, repo / "sweep" / "runs", *first, "--workers", "1",
                                   "--commit", "--", *TINY),
        "slurm": lambda: slurm_task(dirty, 2, "--allow-dirty"),
        "refused": lambda: slurm_task(dirty, 3),
        "submitit": lambda: run_sweep(repo, repo / "sweep" / "submitit", *GRID, "--seeds", "4",
                                      "--submitit", "--cluster", "local", "--", *TINY),
    }  # fmt: skip
    with ThreadPoolExecutor(len(jobs)) as pool:
        futures = {name: pool.submit(job) for name, job in jobs.items()}
    return {name: future.result() for name, future in futures.items()} | {
        "repo": repo,
        "dirty": dirty,
    }


def test_failed_run_reported_and_the_others_finish(sweeps):
    proc, out = sweeps["first"], sweeps["repo"] / "sweep" / "runs"
    assert proc.returncode == 1
    assert "FAILED CartPole-v1__ddpg_uniform__1: exit code 2\n    command: " in proc.stderr
    assert "ddpg_uniform.py --env-id CartPole-v1 --seed 1 --total-timesteps 200" in proc.stderr
    assert "| ddpg_uniform.py: error: --env-id CartPole-v1: DDPG needs a 1-D Box" in proc.stderr
    # reported at once: before the next run has finished
    failed, finished = proc.stderr.index("FAILED"), proc.stderr.index("finished Pendulum-v1")
    assert failed < finished
    assert "1 runs finished, 1 failed" in proc.stdout
    assert "  failed: CartPole-v1__ddpg_uniform__1: exit code 2" in proc.stdout
    (log,) = (out / sweep.RUNNING).glob("CartPole-v1__ddpg_uniform__1__*/sweep.log")
    assert "DDPG needs a 1-D Box" in log.read_text()


def test_finished_run_is_in_out(sweeps):
    out = sweeps["repo"] / "sweep" / "runs"
    (folder,) = run_folders(out)
    assert folder.name.split("__")[:3] == ["Pendulum-v1", "ddpg_uniform", "1"]
    assert last_step(folder) == 200 and (folder / "sweep.log").exists()
    assert config(folder)["runs_dir"] == os.path.relpath(out, sweeps["repo"])  # no machine's path


def test_provenance(sweeps):
    repo = sweeps["repo"]
    (folder,) = run_folders(repo / "sweep" / "runs")
    provenance = config(folder)["provenance"]
    assert provenance["git_commit"] == git(repo, "rev-parse", "HEAD~1")  # before its own commit
    assert git(repo, "rev-parse", "HEAD~1:ddpg_uniform.py") == provenance["script_blob"]
    assert git(repo, "hash-object", "ddpg_uniform.py") == provenance["script_blob"]
    assert provenance["script_dirty"] is False and provenance["dirty"] == []
    assert provenance["files"] == {"ddpg_uniform.py": provenance["script_blob"]}  # no import
    versions = provenance["versions"]
    assert set(versions) == {"python", "torch", "numpy", "numba", "gymnasium", "mujoco"}
    assert versions["torch"] == importlib.metadata.version("torch") and provenance["cpu"]
    assert provenance["args"] == ["--env-id", "Pendulum-v1", "--seed", "1",
                                  "--total-timesteps", "200", *TINY, "--threads", "1"]  # fmt: skip


def test_a_changed_script_is_refused_without_allow_dirty(sweeps):
    proc = sweeps["refused"]
    assert proc.returncode == 2
    last = proc.stderr.splitlines()[-1]  # after the command line that slurm.sbatch echoes
    assert last == "sweep: error: uncommitted changes in ddpg_uniform.py: commit them first, or pass --allow-dirty (no analysis pools such runs)"  # fmt: skip
    assert not [
        f for f in run_folders(sweeps["dirty"] / "sweep" / "runs") if config(f)["seed"] == 3
    ]


def test_provenance_of_a_changed_script_in_a_slurm_array_task(sweeps):
    proc, repo = sweeps["slurm"], sweeps["dirty"]
    assert proc.returncode == 0, proc.stderr
    (folder,) = run_folders(repo / "sweep" / "runs")
    assert config(folder)["seed"] == 2 and last_step(folder) == 200
    provenance = config(folder)["provenance"]
    assert provenance["git_commit"] == git(repo, "rev-parse", "HEAD")
    assert provenance["script_blob"] == git(repo, "hash-object", "ddpg_uniform.py")
    assert provenance["script_blob"] != git(repo, "rev-parse", "HEAD:ddpg_uniform.py")
    assert provenance["script_dirty"] is True and provenance["dirty"] == ["ddpg_uniform.py"]
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 2, 200, tuple(TINY))
    assert sweep.done_folder(folder.parent, run, allow_dirty=True) == folder
    assert sweep.done_folder(folder.parent, run) is None  # a sweep without the flag reruns it


def test_commit_takes_the_run_files_only(sweeps):
    repo = sweeps["repo"]
    (folder,) = run_folders(repo / "sweep" / "runs")
    assert git(repo, "log", "--format=%s").splitlines() == [f"sweep: {folder.name}", "start"]
    files = git(repo, "show", "--name-only", "--format=", "HEAD").splitlines()
    expected = {p.name for p in folder.iterdir() if p.suffix in (".json", ".csv")}
    assert {Path(f).parent.name for f in files} == {folder.name}
    assert {Path(f).name for f in files} == expected >= {"config.json", "eval.csv", "progress.csv"}
    status = git(repo, "status", "--porcelain", "--", "notes.txt", "sweep/runs")
    assert status == "A  notes.txt"  # still staged, not committed; the logs are ignored


def test_submitit_local(sweeps):
    proc = sweeps["submitit"]
    assert proc.returncode == 0, proc.stderr
    assert "1 runs finished, 0 failed" in proc.stdout
    (folder,) = run_folders(sweeps["repo"] / "sweep" / "submitit")
    assert last_step(folder) == 200 and config(folder)["seed"] == 4


@pytest.fixture(scope="module")
def resumed(sweeps):
    """A copy of the first sweep's runs: seed 1 is done; seed 2 has a folder cut short in out and
    the leftovers of a killed attempt in _running/; a run of seed 1 with other flags, not finished.
    Then the sweep of seeds 1 and 2 again."""
    repo = sweeps["repo"]
    out = repo / "sweep" / "resume"
    shutil.copytree(repo / "sweep" / "runs", out)
    (seed1,) = run_folders(out)
    stem = seed1.name.rsplit("__", 1)[0]  # Pendulum-v1__ddpg_uniform__1
    short = out / f"{stem[:-1]}2__1"
    other = out / f"{stem}__1"
    for folder, key, index, value in [(short, "seed", "--seed", 2),
                                      (other, "learning_starts", "--learning-starts", 150)]:  # fmt: skip
        shutil.copytree(seed1, folder)
        cfg = config(folder)
        args = cfg["provenance"]["args"]
        cfg[key], args[args.index(index) + 1] = value, str(value)
        (folder / "config.json").write_text(json.dumps(cfg))
        (folder / "eval.csv").write_text("global_step\n100\n")  # not finished
    killed = out / sweep.RUNNING / sweep.Run("ddpg_uniform", "Pendulum-v1", 2, 200, tuple(TINY)).key
    (killed / f"{stem[:-1]}2__123").mkdir(parents=True)
    before = (seed1 / "eval.csv").read_text()
    proc = run_sweep(repo, out, *GRID, "--seeds", "1-2", "--", *TINY)
    return proc, out, before, seed1, short, other, killed


def test_hours_leaves_the_runs_that_would_end_too_late(sweeps, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(sweeps["repo"] / "sweep" / "runs", out)  # seed 1 done, at its logged speed
    # 1e-9 h (3.6 us) is shorter than any run. 0.0001 h (0.36 s) was not: the tiny run logs
    # about 520 steps per second on an idle machine, and at over 555 its 200 steps fit.
    proc = run_sweep(sweeps["repo"], out, *GRID, "--seeds", "1-2", "--hours", "1e-9", "--", *TINY)
    assert proc.returncode == 0, proc.stderr
    assert "not started: Pendulum-v1__ddpg_uniform__2: about " in proc.stderr
    assert "0 runs finished, 0 failed\n1 runs not started (Pendulum-v1 1): they would end after --hours 1e-09" in proc.stdout  # fmt: skip
    assert len(run_folders(out)) == 1 and not list(out.glob(f"{sweep.RUNNING}/Pendulum-v1*"))


def test_resume_skips_the_done_and_reruns_the_rest(resumed):
    proc, out, before, seed1, short, other, killed = resumed
    assert proc.returncode == 0, proc.stderr
    assert "2 runs: 1 done already, 1 to run" in proc.stdout
    assert (seed1 / "eval.csv").read_text() == before  # skipped, untouched
    assert not short.exists() and not killed.exists()  # removed: nothing to pool twice
    assert other.exists()  # another sweep's run: left alone
    for seed in [1, 2]:
        run = sweep.Run("ddpg_uniform", "Pendulum-v1", seed, 200, tuple(TINY))
        (folder,) = sweep.attempts(out, run)  # exactly one folder of each run
        assert sweep.finished(folder)
    assert len(run_folders(out)) == 3  # the two runs and the run with other flags
    respelled = ("--learning-starts=100", "--eval-every=100", "--eval-episodes", "1")
    assert sweep.done_folder(out, sweep.Run("ddpg_uniform", "Pendulum-v1", 2, 200, respelled))
    fewer = sweep.Run("ddpg_uniform", "Pendulum-v1", 2, 200, tuple(TINY[:4]))
    assert sweep.done_folder(out, fewer) is None  # the run asked for --eval-episodes too


FLAG_ERRORS = {
    "--eval-ev 5": "--eval-ev is not a flag of the script (no abbreviations) for ddpg_uniform.py",
    "--alpha 0.5": "--alpha is not a flag of the script (no abbreviations) for ddpg_uniform.py",
    "--batch-size 0.5": "--batch-size 0.5: not an int for ddpg_uniform.py",
    "--tau": "--tau needs a value for ddpg_uniform.py",
    "--save-model=yes": "--save-model is a switch: give --save-model or --no-save-model, without a value for ddpg_uniform.py",
}  # fmt: skip


@pytest.mark.parametrize("flags", FLAG_ERRORS)
def test_flags_are_checked_against_the_script_before_any_run(flags, tmp_path, capsys):
    argv = ["--out", str(tmp_path / "out"), *GRID, "--seeds", "1", "--", *flags.split()]
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(argv)
    assert exit_info.value.code == 2 and not (tmp_path / "out").exists()
    assert capsys.readouterr().err == f"sweep: error: the flags after --: {FLAG_ERRORS[flags]}\n"


def test_flags_each_script_takes_pass(tmp_path):
    fields = sweep.script_fields("ddpg_per_rank")
    assert fields["alpha"] == "float" and fields["save_model"] == "bool"
    assert fields["random_steps"] == "int"
    good = ["--alpha", "0.5", "--no-save-model", "--eval-every=100", "--tau", "1e-3"]
    assert sweep.flag_error(good, fields) is None
    for name in sweep.PRESETS:  # every preset's flags are flags of its scripts
        assert sweep.checked(sweep.preset_runs(name))


def test_presets():
    sizes = {"paper": 105, "quick": 20, "field": 45, "cause": 33, "no-l2": 15, "sensitivity": 165,
             "replication": 20, "ten-seeds": 30, "walker2d-1m": 15}  # fmt: skip
    assert {name: len(sweep.preset_runs(name)) for name in sweep.PRESETS} == sizes
    for name in sweep.PRESETS:
        runs = sweep.preset_runs(name)
        assert len(set(runs)) == len(runs), name
    uniform = sweep.preset_runs("field", ["ddpg_uniform"])
    assert len(uniform) == 15 and {run.script for run in uniform} == {"ddpg_uniform"}
    flags = sweep.flag_values(list(uniform[0].extra))
    assert flags == {"buffer_size": "1000000", "batch_size": "256", "actor_lr": "1e-3",
                     "critic_lr": "1e-3", "tau": "0.005", "critic_l2": "0", "ou_theta": "1",
                     "ou_sigma": "0.1", "random_steps": "25000", "learning_starts": "25000",
                     "eval_every": "5000"}  # fmt: skip
    settings = Counter(
        tuple(f for f in run.extra if f not in ("--eval-every", "1000", "5000"))
        for run in sweep.preset_runs("sensitivity")
    )
    assert settings[()] == 15  # Hopper's default point at 100,000 steps
    assert len(settings) == 6 and set(settings.values()) == {15, 30}
    # the replication: stage 3's runs of uniform and rank-based PER at --critic-lr 1e-4, each
    # on the seed five above
    lead = {
        (run.script, run.env_id, run.seed + 5, run.total_timesteps, run.extra)
        for run in sweep.preset_runs("sensitivity", ["ddpg_uniform", "ddpg_per_rank"])
        if "--critic-lr" in run.extra
    }
    replication = sweep.preset_runs("replication")
    assert {(r.script, r.env_id, r.seed, r.total_timesteps, r.extra) for r in replication} == lead
    assert replication[0].env_id == "InvertedDoublePendulum-v5"  # the short task first
    # the cause study: the field settings with one change each, seed 1 of every change first
    cause = sweep.preset_runs("cause")
    changes = [
        {k: v for k, v in sweep.flag_values(list(run.extra)).items() if flags.get(k) != v}
        for run in cause
    ]
    assert [run.seed for run in cause[:10]] == [1] * 10
    assert changes[:10:2] == [
        {"hidden_1": "256", "hidden_2": "256", "critic_action_layer": "1", "output_init": "0.0625"},
        {"hidden_1": "256", "hidden_2": "256"},
        {"critic_action_layer": "1"},
        {"output_init": "0.0577"},
        {"random_steps": "0"},
    ]
    assert [(run.env_id, run.seed) for run in cause[30:]] == [
        ("HalfCheetah-v5", s) for s in (1, 2, 3)
    ]
    assert changes[30:] == [{"random_steps": "0"}] * 3
    assert all(len(run.extra) == len(set(run.extra[::2])) * 2 for run in cause)  # no flag twice


def test_with_flags_replaces_values_and_appends_new_flags():
    base = ["--tau", "0.005", "--batch-size", "256"]
    assert sweep.with_flags(base, ["--tau", "0.01", "--hidden-1", "64"]) == [
        "--tau", "0.01", "--batch-size", "256", "--hidden-1", "64",
    ]  # fmt: skip
    assert sweep.with_flags(base, []) == base


def test_out_naming_a_file_is_bad_input(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--out", str(tmp_path / "file"), *GRID, "--seeds", "1"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == f"sweep: error: --out {tmp_path / 'file'}: not a folder\n"


CORRUPT_EVALS = {
    "empty last global_step": ("global_step,eval_return_mean\n100,1.0\n,2.0\n", "eval.csv line 3, column global_step: empty"),
    "no global_step column": ("step,eval_return_mean\n200,1.0\n", "eval.csv lacks one of the columns"),
    "half-written last row": ("global_step,eval_return_mean,eval_return_std\n200,10\n", "eval.csv line 2: 2 fields"),
    "not utf-8": (b"\xff\xfe\x00", "unreadable (UnicodeDecodeError"),
    "empty": ("", "eval.csv lacks one of the columns"),
    "steps out of order": ("global_step,eval_return_mean\n100,1.0\n50,1.0\n200,1.0\n", "eval.csv: steps not strictly increasing"),
    "a step past the budget": ("global_step,eval_return_mean\n100,1.0\n300,1.0\n", "eval.csv: step 300 passes total_timesteps 200"),
    "cut short": ("global_step,eval_return_mean\n100,1.0\n", "incomplete: eval.csv reaches step 100"),
}  # fmt: skip
PROGRESS = "global_step,episodic_return,episodic_length,sps,replay_age\n100,1.0,100,50,\n200,1.0,100,50,3\n"


def write_attempt(out, run, evals="global_step,eval_return_mean\n100,1.0\n200,2.0\n",
                  progress=PROGRESS, counts="replays,transitions\n0,200\n"):  # fmt: skip
    """A folder of the run in out, as the scripts and the sweep leave it; None drops a file."""
    folder = out / f"{run.name}__1"
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(fake_config(run.args) | {"provenance": {
        "args": run.args, "script_dirty": False}}))  # fmt: skip
    for name, text in [("eval.csv", evals), ("progress.csv", progress), ("replay_counts.csv", counts)]:  # fmt: skip
        if text is not None:
            write = (folder / name).write_bytes if isinstance(text, bytes) else (folder / name).write_text  # fmt: skip
            write(text)
    return folder


@pytest.mark.parametrize("case", CORRUPT_EVALS)
def test_a_corrupt_run_folder_is_not_done_and_named(case, tmp_path):
    text, reason = CORRUPT_EVALS[case]
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ())
    folder = write_attempt(tmp_path, run, evals=text)
    assert analysis_runs.unusable(str(folder)).startswith(reason)  # the analysis's own test
    assert sweep.done_folder(tmp_path, run) is None
    (line,) = sweep.describe_attempts(tmp_path, [run], allow_dirty=False)
    assert line.startswith(f"not done: {folder}: {reason}") and line.endswith("starts again")
    assert sweep.expected_seconds(run, sweep.finished_speeds(tmp_path)) is None


@pytest.mark.parametrize("progress, counts, reason", [
    (None, "replays,transitions\n0,200\n", "unreadable (FileNotFoundError"),
    (PROGRESS + "300,1.0,10", "replays,transitions\n0,200\n", "progress.csv line 4: 3 fields"),
    (PROGRESS, None, "replay_counts.csv is missing"),
])  # fmt: skip
def test_a_missing_or_half_written_log_is_not_done(progress, counts, reason, tmp_path):
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ())
    folder = write_attempt(tmp_path, run, progress=progress, counts=counts)
    assert analysis_runs.unusable(str(folder)).startswith(reason)
    assert sweep.done_folder(tmp_path, run) is None
    write_attempt(tmp_path / "whole", run)
    assert sweep.done_folder(tmp_path / "whole", run) is not None  # the same run, whole: done


def test_a_folder_of_the_run_with_a_broken_config_is_named_and_moved_aside(tmp_path):
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ())
    folder = write_attempt(tmp_path, run)
    (folder / "config.json").write_text("{half")
    broken = tmp_path / f"{run.name}__2"
    broken.mkdir()  # no config.json at all
    assert sweep.done_folder(tmp_path, run) is None
    lines = sweep.describe_attempts(tmp_path, [run], allow_dirty=False)
    assert lines == [f"not done: {f}: config.json is missing or broken; moved to "
                     f"{tmp_path / sweep.ASIDE} when the run starts again" for f in (folder, broken)]  # fmt: skip
    sweep.clear_attempts(tmp_path, run, allow_dirty=False)
    assert not folder.exists() and (tmp_path / sweep.ASIDE / folder.name / "config.json").exists()
    assert (tmp_path / sweep.ASIDE / broken.name).is_dir()


def test_an_env_id_with_a_namespace_runs_and_resumes(tmp_path):
    # The scripts join the run folder's name to --runs-dir as a path: tiny/TinyChain-v0 puts it
    # in tiny/. The sweep finds it there, counts it done, and the analysis reads it.
    env_id = "tiny_env:tiny/TinyChain-v0"  # the module registers the id as it is imported
    env = ENV | {"PYTHONPATH": str(REPO / "tests")}
    args = ["--scripts", "ddpg_uniform", "--env-ids", env_id, "--total-timesteps", "200"]
    args += ["--seeds", "1", "--allow-dirty", "--", *TINY]
    out = tmp_path / "out"
    first = run_sweep(REPO, out, *args, env=env)
    assert first.returncode == 0, first.stderr
    (folder,) = run_folders(out / "tiny_env:tiny")
    assert folder.name.startswith("TinyChain-v0__ddpg_uniform__1__") and last_step(folder) == 200
    again = run_sweep(REPO, out, *args, env=env)
    assert again.returncode == 0 and "1 runs: 1 done already, 0 to run" in again.stdout
    (run,), refused = analysis_runs.usable_runs([str(out)])
    assert run.env_id == env_id and refused == []


def test_a_seed_range_too_long_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--out", str(tmp_path / "out"), *GRID, "--seeds", "1-100000000"])
    assert exit_info.value.code == 2 and not (tmp_path / "out").exists()
    assert (
        capsys.readouterr().err
        == "sweep: error: --seeds: 1-100000000 names more than 10,000 seeds\n"
    )


def test_an_unwritable_out_is_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "out"  # below a file: it cannot be made
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--out", str(out), *GRID, "--seeds", "1", "--", *TINY])
    lines = capsys.readouterr().err.splitlines()
    assert exit_info.value.code == 2 and lines == [f"sweep: error: --out {out}: Not a directory"]


def test_no_git_on_path_is_one_line(tmp_path):
    (tmp_path / "bin").mkdir()
    env = ENV | {"PATH": str(tmp_path / "bin")}  # the sweep runs python as sys.executable
    proc = run_sweep(REPO, tmp_path / "out", *GRID, "--seeds", "1", "--", *TINY, env=env)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines()[-1].startswith("sweep: error: cannot run git: ")
    assert "Traceback" not in proc.stderr


def test_expected_seconds_reads_the_finished_runs_once_per_sweep(monkeypatch, tmp_path):
    calls = []
    real = sweep.finished_speeds
    monkeypatch.setattr(sweep, "finished_speeds", lambda out: calls.append(out) or real(out))
    monkeypatch.setattr(sweep, "start", lambda run, out, dirty: None)
    finished_run(tmp_path, "a", "Slow", sps=1)
    runs = [sweep.Run("ddpg_uniform", "Slow", seed, 10_000, ()) for seed in range(5)]
    later = sweep.run_local(runs, tmp_path, 1, False, print, sweep.time.time() + 60, print)
    assert len(later) == 5 and calls == [tmp_path]


# ----------------------------------------------------------------------- the run's lock


@pytest.fixture
def sleeper():
    """A live process of this host, to stand for another sweep that holds a lock."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield proc
    proc.kill()
    proc.wait()


def write_lock(out, run, **holder):
    path = sweep.lock_path(out, run)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(holder))
    return path


def test_a_held_run_is_skipped_and_its_files_left_alone(sweeps, sleeper):
    repo = sweeps["repo"]
    out = repo / "sweep" / "held"
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 7, 200, tuple(TINY))
    lock = write_lock(out, run, host=sweep.socket.gethostname(), pid=sleeper.pid)
    staging = out / sweep.RUNNING / run.key
    (staging / "Pendulum-v1__ddpg_uniform__7__1").mkdir(parents=True)  # the other sweep's run
    proc = run_sweep(repo, out, *GRID, "--seeds", "7", "--", *TINY)
    assert proc.returncode == 0, proc.stderr
    assert f"skipped Pendulum-v1__ddpg_uniform__7: {socket_name()} pid {sleeper.pid} holds {lock}" in proc.stderr  # fmt: skip
    assert "0 runs finished, 0 failed, 1 skipped (another sweep's)" in proc.stdout
    assert (staging / "Pendulum-v1__ddpg_uniform__7__1").is_dir() and lock.exists()


def test_a_run_finished_by_another_sweep_after_this_one_listed_it_is_skipped(sweeps, tmp_path):
    """Two sweeps share a folder and list its runs at their start. When one finishes a run and
    releases its lock, the other, reaching that run later, must not run it again."""
    (source,) = run_folders(sweeps["repo"] / "sweep" / "runs")
    out = tmp_path / "out"
    runs = [sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, tuple(TINY))]  # listed: not done
    shutil.copytree(source, out / source.name)  # then the other sweep finished it
    results = []
    later = sweep.run_local(runs, out, 1, False, results.append)
    assert later == [] and len(results) == 1
    assert results[0].skipped == f"finished meanwhile by another sweep: {out / source.name}"
    assert run_folders(out) == [out / source.name] and sweep.finished(out / source.name)
    assert not list((out / sweep.RUNNING).glob("*")), "no lock and no staging left behind"


def socket_name():
    return sweep.socket.gethostname()


def test_locks(tmp_path, sleeper):
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, ())
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)  # fmt: skip
    write_lock(tmp_path, run, host=socket_name(), pid=int(dead.stdout))  # its process has ended
    path = sweep.take_lock(tmp_path, run)  # stale: taken over
    assert json.loads(path.read_text())["pid"] == os.getpid()
    with pytest.raises(sweep.Held, match=f"pid {os.getpid()} holds"):
        sweep.take_lock(tmp_path, run)  # held, if only by this very process
    sweep.release_lock(path)
    assert not path.exists()
    write_lock(tmp_path, run, host="another-host", pid=os.getpid())
    with pytest.raises(sweep.Held, match="another-host pid"):  # nothing here can tell: held
        sweep.take_lock(tmp_path, run)
    write_lock(tmp_path, run, host=socket_name(), pid=sleeper.pid)
    with pytest.raises(sweep.Held):
        sweep.take_lock(tmp_path, run)
    sweep.release_lock(path)  # not this process's lock: left alone
    assert path.exists()


def test_no_lock_is_left_after_a_sweep(sweeps):
    out = sweeps["repo"] / "sweep" / "runs"
    assert not list((out / sweep.RUNNING).glob("*.lock"))


def test_interrupted_submitit_sweep_cancels_its_jobs(monkeypatch, tmp_path, capsys):
    class Job:
        def __init__(self, job_id, refuses=False):
            self.job_id, self.refuses, self.cancelled = job_id, refuses, False

        def done(self):
            return False

        def cancel(self, check=True):
            if self.refuses:
                raise RuntimeError("scancel: error")
            self.cancelled = True

    jobs = [Job("11_0"), Job("11_1"), Job("11_2", refuses=True)]

    class Executor:
        def __init__(self, folder, cluster):
            pass

        def update_parameters(self, **parameters):
            pass

        def map_array(self, function, *columns):
            return jobs

    def interrupt(seconds):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep.submitit, "AutoExecutor", Executor)
    monkeypatch.setattr(sweep.time, "sleep", interrupt)
    args, runs = sweep.parse_args(["--out", str(tmp_path), *GRID, "--seeds", "1-3", "--submitit"])
    with pytest.raises(KeyboardInterrupt):
        sweep.run_submitit(runs, args, print)
    assert [job.cancelled for job in jobs] == [True, True, False]
    err = capsys.readouterr().err
    assert "sweep: cancelled 2 jobs: 11_0 11_1\n" in err
    assert "sweep: could not cancel 1 jobs; cancel them with: scancel 11_2\n" in err


# ------------------------------------------------------------------------------ git


def test_git_is_retried_on_any_lock(monkeypatch):
    messages = [
        "fatal: Unable to create '/r/.git/index.lock': File exists.",
        "error: cannot lock ref 'refs/heads/main': Unable to create '/r/.git/refs/heads/main.lock': File exists.",
        "",
    ]  # fmt: skip
    calls = []

    def run(command, **kwargs):
        calls.append(command)
        message = messages[len(calls) - 1]
        return subprocess.CompletedProcess(command, 1 if message else 0, "", message)

    monkeypatch.setattr(provenance.subprocess, "run", run)
    monkeypatch.setattr(provenance.time, "sleep", lambda seconds: None)
    assert provenance.git(Path("."), "commit").returncode == 0 and len(calls) == 3
    calls.clear()
    messages[0] = "fatal: not a git repository"
    assert provenance.git(Path("."), "commit").returncode == 1 and len(calls) == 1  # no retry


def test_a_failed_commit_keeps_the_run_and_is_reported_apart(sweeps, tmp_path):
    out = tmp_path / "outside"  # not in the repository: git cannot commit the run there
    proc = run_sweep(sweeps["repo"], out, *GRID, "--seeds", "5", "--commit", "--", *TINY)
    assert proc.returncode == 1
    (folder,) = run_folders(out)
    assert sweep.finished(folder)
    assert "1 runs finished, 0 failed\n" in proc.stdout and "FAILED" not in proc.stderr
    assert f"  not committed (the run is kept): {folder}: git " in proc.stdout
    assert f"finished {folder.name}; not committed: git " in proc.stderr


def test_the_ten_seeds_preset_is_the_command_line_of_its_sweep(tmp_path):
    """The preset's runs are those of the command that started the sweep into sweep/seeds_6-10,
    key for key and in the same order, so either resumes what the other began."""
    _, by_hand = sweep.parse_args(["--env-ids", "Hopper-v5", "Walker2d-v5", "--seeds", "6-10",
                                   "--total-timesteps", "300000", "--out", str(tmp_path),
                                   "--workers", "1", "--commit", "--", "--eval-every", "5000"])  # fmt: skip
    args, preset = sweep.parse_args(["--preset", "ten-seeds"])
    assert [run.key for run in preset] == [run.key for run in by_hand]
    assert len(preset) == 30 and args.out == REPO / "sweep" / "seeds_6-10"


def test_the_walker2d_1m_preset_runs_uniform_and_rank_based_first():
    runs = sweep.preset_runs("walker2d-1m")
    assert [run.script for run in runs] == ["ddpg_uniform", "ddpg_per_rank"] * 5 + [
        "ddpg_per_proportional"] * 5  # fmt: skip
    assert [run.seed for run in runs] == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 1, 2, 3, 4, 5]
    assert {(run.env_id, run.total_timesteps, run.extra) for run in runs} == {
        ("Walker2d-v5", 1_000_000, ("--eval-every", "10000"))}  # fmt: skip
    assert sweep.PRESETS["walker2d-1m"].out == "sweep/walker2d_1m"


def test_the_quick_preset_ends_with_its_analysis(monkeypatch, tmp_path, capsys):
    commands = []

    def analysis(command, cwd):  # writes the paper grid's results.md, as the analysis would
        assert cwd == REPO  # python -m plots runs from the repository's root
        commands.append(command)
        (tmp_path / "_analysis").mkdir(exist_ok=True)
        shutil.copy(REPO / "results" / "paper" / "results.md", tmp_path / "_analysis")
        return subprocess.CompletedProcess(command, 0)

    monkeypatch.setattr(sweep, "sweep", lambda runs, args: 0)
    monkeypatch.setattr(sweep.subprocess, "run", analysis)
    assert sweep.main(["--preset", "quick", "--out", str(tmp_path)]) == 0
    assert commands == [[sys.executable, "-m", "plots", "analyze", str(tmp_path),
                         "--out", str(tmp_path / "_analysis")]]  # fmt: skip
    # then the preset's result: the paper table's heading and rank-based PER's row on its task
    printed = capsys.readouterr().out.splitlines()
    results = tmp_path / "_analysis" / "results.md"
    assert printed[-3] == f"The paper's measures ({results}):"
    assert printed[-2].startswith("| task | variant | max average return |")
    assert printed[-1].startswith("| InvertedPendulum-v5 | PER, rank-based |")
    assert printed[-1].endswith("|") and printed[-1].count("|") == printed[-2].count("|")
    (tmp_path / "_analysis" / "results.md").write_text("# results\n\n## Runs\n")
    assert sweep.show_result(results, "The paper's measures", "| InvertedPendulum-v5 |") == 1
    assert capsys.readouterr().err.endswith('under "The paper\'s measures"\n')
    assert sweep.main(["--preset", "paper", "--out", str(tmp_path)]) == 0 and len(commands) == 1
    monkeypatch.setattr(sweep, "sweep", lambda runs, args: 1)  # a run failed: nothing to analyse
    assert sweep.main(["--preset", "quick", "--out", str(tmp_path)]) == 1 and len(commands) == 1


def test_a_run_folder_name_taken_already_moves_to_the_next_second(sweeps, tmp_path):
    """Two runs of one script, env id and seed with other flags, started in the same second,
    name their folders alike: the second to finish moves to the next free second."""
    (source,) = run_folders(sweeps["repo"] / "sweep" / "runs")
    out = tmp_path / "out"
    run = sweep.Run("ddpg_uniform", "Pendulum-v1", 1, 200, tuple(TINY))
    staging = out / sweep.RUNNING / run.key
    shutil.copytree(source, staging / source.name)
    (staging / sweep.LOG).write_text("the log\n")
    shutil.copytree(source, out / source.name)  # the other run, finished first
    stem, unix_time = source.name.rsplit("__", 1)
    (out / f"{stem}__{int(unix_time) + 1}").mkdir()  # and a run of the next second

    class Exited:
        def wait(self):
            return 0

    provenance = config(source)["provenance"]
    launch = sweep.Launch(run, ["python"], staging, provenance, Exited(), sweep.lock_path(out, run))
    result = sweep.finish(launch, commit=False)
    assert result.error is None and result.folder == out / f"{stem}__{int(unix_time) + 2}"
    assert sweep.finished(result.folder) and (result.folder / sweep.LOG).read_text() == "the log\n"
    assert sweep.finished(out / source.name) and not staging.exists()
