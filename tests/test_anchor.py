"""plots/anchor.py and its data: the committed anchor files are Tianshou's, byte for byte; the
loader shifts env_step by the warm-up; the comparison gives the right IQMs and P(ours > theirs)
on runs made from the anchor itself; bad input exits with code 2."""

import csv
import hashlib
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from plots import anchor

REPO = pathlib.Path(__file__).resolve().parent.parent

# Recorded from thu-ml/tianshou at 39acf2094d96268d92ebb54dcbfc3de76d702567 (data/anchor/README.md):
# our file -> (git blob of the source path, sha256 of its bytes).
SOURCE = {
    "tianshou_ddpg_Hopper-v3.csv": (
        "b8b208cd2f04b73d2c0578a3878ebcd3f9522b91",
        "61c546b8808d529d44d9dfa0f82dea69c6d87d5f89f2108a9bc1d7f4b0ca89a1",
    ),
    "tianshou_ddpg_Walker2d-v3.csv": (
        "e817466f042037d922251c7d9b1c3c73a5327da2",
        "01fd8d1dd7758544b5b43d76eefed453b34ec9afa7ddc525b6f591197712ce9a",
    ),
    "tianshou_ddpg_HalfCheetah-v3.csv": (
        "b51ee5eb4b17578ec1fe2bfc1be2349e217cb0f6",
        "5b8d234bf363e62d4858f8a15892b22533cf3700bdeb2a1c4280631dda2a0a4e",
    ),
    "LICENSE-tianshou": (
        "6a7aa81e6e9782f1cec1f20b14439238465d638e",
        "62ee029951e18011e3622540809ede88b0b72286e89df23b213d63fb9a89a65e",
    ),
}
ENV = "Hopper-v5"  # the task of the synthetic runs; its anchor is Hopper-v3


@pytest.mark.parametrize("name", sorted(SOURCE))
def test_committed_files_are_the_sources_bytes(name):
    data = (REPO / "data" / "anchor" / name).read_bytes()
    blob, sha256 = SOURCE[name]
    assert hashlib.sha256(data).hexdigest() == sha256
    assert hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest() == blob  # git hash-object


def test_loader_adds_the_warmup_to_env_step(tmp_path):
    path = tmp_path / "anchor.csv"
    path.write_text(
        "env_step,rew,rew:shaded,rew:seed_0_x/test_rew.csv,rew:seed_1_x/test_rew.csv\r\n"
        "0,1.5,0.5,1.0,2.0\r\n5000,3.5,0.5,3.0,4.0\r\n"
    )
    loaded = anchor.load_anchor("Hopper-v3", str(path))
    assert loaded.steps.tolist() == [25_000, 30_000]
    assert loaded.returns.tolist() == [[1.0, 3.0], [2.0, 4.0]]  # one row per seed
    assert loaded.seeds == ["seed_0_x/test_rew.csv", "seed_1_x/test_rew.csv"]


def test_committed_anchor_rows_land_at_env_step_plus_warmup():
    for anchor_env_id in anchor.ANCHOR_TASKS.values():
        loaded = anchor.load_anchor(anchor_env_id)
        with open(anchor.anchor_path(anchor_env_id), newline="") as f:
            rows = list(csv.reader(f))
        row = next(r for r in rows[1:] if r[0] == "75000")  # the 100k-step row
        column = int(np.flatnonzero(loaded.steps == 100_000)[0])
        assert loaded.returns.shape == (10, len(rows) - 1)
        assert loaded.returns[:, column].tolist() == [float(v) for v in row[3:]]
        assert loaded.steps[0] == anchor.ANCHOR_WARMUP


def test_loader_refuses_a_file_without_seed_columns(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("env_step,rew\n0,1\n")
    with pytest.raises(anchor.AnchorError, match="rew:seed_"):
        anchor.load_anchor("Hopper-v3", str(path))


def write_run(root, seed, steps, returns, total=300_000, script="ddpg_uniform", flags=None,
              losses=None):  # fmt: skip
    """A run folder as the scripts write it, with the evaluation `returns` at `steps`, `flags`
    added to config.json, and progress.csv rows (global_step, qf_loss) from `losses`."""
    unix_time = 1000 + seed + 100 * bool(flags)  # a setting's runs start after the base's
    path = os.path.join(root, f"{ENV}__{script}__{seed}__{unix_time}")
    os.makedirs(path)
    config = {"env_id": ENV, "seed": seed, "total_timesteps": total, "eval_every": 5000}
    config["provenance"] = {"git_commit": "c0", "script_blob": "b1", "script_dirty": False}
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump({**config, **(flags or {})}, f)
    with open(os.path.join(path, "eval.csv"), "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["global_step", "eval_return_mean"])
        writer.writerows(zip(steps, returns))
    with open(os.path.join(path, "progress.csv"), "w", newline="") as f:
        rows = [(step, 100.0, loss) for step, loss in (losses or [(1000, "")])]
        csv.writer(f).writerows([["global_step", "sps", "qf_loss"], *rows])
    return path


def runs_from_anchor(root, shift, last=300_000, total=300_000):
    """Ten runs whose seed k scores the anchor's seed k plus `shift` at each of its steps."""
    theirs = anchor.load_anchor("Hopper-v3")
    keep = theirs.steps <= last
    for k, returns in enumerate(theirs.returns[:, keep]):
        write_run(root, k + 1, theirs.steps[keep].astype(int), returns + shift, total)
    return theirs


def pooled(root, **kwargs):
    pools, refused = anchor.pool_runs([str(root)], **kwargs)
    assert not refused
    return pools[ENV]["ddpg_uniform"]


def hand_iqm(scores):
    """Ten scores: drop the two lowest and the two highest, average the six left."""
    return np.mean(np.sort(scores)[2:8])


@pytest.mark.parametrize("shift, p", [(1e6, 1.0), (-1e6, 0.0), (0.0, 0.5)])
def test_comparison_of_the_anchor_with_itself_shifted(tmp_path, shift, p):
    theirs = runs_from_anchor(tmp_path, shift)
    rows = anchor.compare_task(theirs, pooled(tmp_path), reps=200)
    assert [row["step"] for row in rows] == list(anchor.CHECK_STEPS)
    for row in rows:
        scores = theirs.returns[:, np.flatnonzero(theirs.steps == row["step"])[0]]
        assert row["n_ours"] == row["n_theirs"] == 10
        assert row["theirs"][0] == pytest.approx(hand_iqm(scores))
        assert row["ours"][0] == pytest.approx(hand_iqm(scores) + shift)
        assert row["p"][0] == p
        assert row["p"][1] <= p <= row["p"][2]
        if shift:  # every pair of runs, in every resample, orders the same way
            assert row["p"][1] == row["p"][2] == p


def test_steps_our_runs_lack_are_named_missing(tmp_path):
    theirs = runs_from_anchor(tmp_path, 0.0, last=150_000, total=150_000)
    rows = anchor.compare_task(theirs, pooled(tmp_path), reps=50)
    assert "missing" not in rows[0]
    assert [row["missing"] for row in rows[1:]] == ["not reached (our runs reach 150,000)"] * 2


def test_a_step_without_an_evaluation_of_ours_is_not_interpolated(tmp_path):
    steps = np.arange(7_500, 300_001, 7_500)  # no evaluation at 100k or 200k
    write_run(tmp_path, 1, steps, np.ones(len(steps)))
    rows = anchor.compare_task(anchor.load_anchor("Hopper-v3"), pooled(tmp_path), reps=50)
    assert [row.get("missing") for row in rows] == ["no evaluation of ours at this step"] * 2 + [
        None
    ]


def run_cli(*args):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "plots", "anchor", *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, env=env, cwd=REPO)


def test_cli_writes_the_table_and_the_figure(tmp_path):
    runs_from_anchor(tmp_path / "runs", 1e6, last=150_000, total=150_000)
    done = run_cli(tmp_path / "runs", "--out", tmp_path / "out", "--reps", 50)
    assert done.returncode == 0, done.stderr
    table, figure = tmp_path / "out" / "anchor.md", tmp_path / "out" / "anchor.png"
    losses = tmp_path / "out" / "critic_loss.png"
    assert done.stdout.split() == ["wrote", str(table), "wrote", str(figure), "wrote", str(losses)]
    text = table.read_text()
    assert "| 100,000 | uniform | 10 |" in text
    assert "| 1.00 [1.00, 1.00] |" in text
    assert "300,000 steps, uniform: not reached (our runs reach 150,000)." in text
    assert figure.stat().st_size > 0


def test_cli_uses_unfinished_runs_only_when_asked(tmp_path):
    runs_from_anchor(tmp_path / "runs", 0.0, last=150_000, total=300_000)  # still going
    refused = run_cli(tmp_path / "runs", "--out", tmp_path / "out", "--reps", 20)
    assert refused.returncode == 2
    assert refused.stderr.splitlines()[-1].endswith("(unfinished runs need --include-running)")
    flags = ["--out", tmp_path / "out", "--reps", 20, "--include-running"]
    done = run_cli(tmp_path / "runs", *flags)
    assert done.returncode == 0, done.stderr
    assert "200,000 steps, uniform: not reached" in (tmp_path / "out" / "anchor.md").read_text()


@pytest.mark.parametrize(
    "args, message",
    [
        (["missing-folder"], "no such folder"),
        (["EMPTY"], "no usable runs of Hopper-v5, Walker2d-v5, HalfCheetah-v5"),
        (["EMPTY", "--reps", "0"], "--reps must be at least 1"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    args = [str(tmp_path) if arg == "EMPTY" else arg for arg in args]
    done = run_cli(*args, "--out", tmp_path / "out")
    assert done.returncode == 2
    assert len(done.stderr.splitlines()) == 1 and message in done.stderr
    assert not (tmp_path / "out").exists()


def test_base_pools_each_setting_apart_and_compares_it_with_the_base(tmp_path):
    base, changed = tmp_path / "field", tmp_path / "cause"
    long, short = np.arange(5000, 150_001, 5000), np.arange(5000, 100_001, 5000)
    for seed in range(1, 5):
        losses = [(50_000, 1.0), (90_000, 10.0 * seed**2), (120_000, 1e6)]  # the last: after 100k
        write_run(base, seed, long, np.full(len(long), 100.0 + seed), 150_000, losses=losses)
        write_run(changed, seed, short, np.full(len(short), 500.0 + seed), 100_000,
                  flags={"hidden_1": 256}, losses=[(50_000, 2.0)])  # fmt: skip
    write_run(changed, 9, short, np.zeros(len(short)), 100_000, flags={"hidden_1": 64, "tau": 0.1})
    pools, refused = anchor.pool_by_setting([str(base), str(changed)], str(base), None)
    assert not refused
    setting = "uniform: --hidden-1 256 (100,000-step runs)"
    assert list(pools[ENV]) == ["uniform: base", setting, "uniform: --hidden-1 64 --tau 0.1 (100,000-step runs)"]  # fmt: skip
    assert [run.seed for run in pools[ENV][setting]] == [1, 2, 3, 4]
    assert (
        anchor.largest_critic_loss(pools[ENV]["uniform: base"], 100_000) == 65.0
    )  # of 10, 40, 90, 160
    lines = anchor.base_tables(pools, [100_000], reps=100, seed=0)
    rows = {line.split(" | ")[1]: line for line in lines if line.startswith("| 100,000 |")}
    # IQM of 101..104: the mean of 102 and 103; every run of the setting beats every base run
    assert rows[setting].startswith(f"| 100,000 | {setting} | 4 | 502.5 [")
    assert rows[setting].endswith("| 1.00 [1.00, 1.00] | 2.0 |")
    assert rows["uniform: base"].startswith("| 100,000 | uniform: base | 4 | 102.5 [")
    assert rows["uniform: base"].endswith("| n/a | 65.0 |")
    # per run, for critic_loss.png: seed 3's largest loss by 100k is 90, its return 103
    run = pools[ENV]["uniform: base"][2]
    assert (anchor.critic_loss_by(run, 100_000), anchor.return_at(run, 100_000)) == (90.0, 103.0)
    assert np.isnan(anchor.return_at(run, 102_500))
    # an episode that ended at the step counts; none before the first one
    assert anchor.critic_loss_by(run, 50_000) == 1.0
    assert np.isnan(anchor.critic_loss_by(run, 49_999))


def test_each_variant_is_compared_with_its_own_base(tmp_path):
    base, changed = tmp_path / "field", tmp_path / "cause"
    steps = np.arange(5000, 100_001, 5000)
    for seed in range(1, 4):
        write_run(base, seed, steps, np.full(len(steps), 100.0 + seed), 100_000)
        write_run(base, seed, steps, np.full(len(steps), 900.0 + seed), 100_000,
                  script="ddpg_per_rank")  # fmt: skip
        for script in ("ddpg_uniform", "ddpg_per_rank"):  # between the two bases
            write_run(changed, seed, steps, np.full(len(steps), 500.0 + seed), 100_000,
                      script=script, flags={"tau": 0.1})  # fmt: skip
    pools, refused = anchor.pool_by_setting([str(base), str(changed)], str(base), None)
    assert not refused
    assert set(list(pools[ENV])[:2]) == {"uniform: base", "PER, rank-based: base"}  # bases first
    lines = anchor.base_tables(pools, [100_000], reps=100, seed=0)
    rows = {line.split(" | ")[1]: line for line in lines if line.startswith("| 100,000 |")}
    assert "| 1.00 [1.00, 1.00] |" in rows["uniform: --tau 0.1"]
    assert "| 0.00 [0.00, 0.00] |" in rows["PER, rank-based: --tau 0.1"]
    assert "| n/a |" in rows["PER, rank-based: base"]


def test_cli_base_must_be_one_of_the_folders(tmp_path):
    runs_from_anchor(tmp_path / "runs", 0.0, last=150_000, total=150_000)
    done = run_cli(tmp_path / "runs", "--base", tmp_path / "other", "--out", tmp_path / "out")
    assert done.returncode == 2 and "--base" in done.stderr and len(done.stderr.splitlines()) == 1
    assert not (tmp_path / "out").exists()
    done = run_cli(tmp_path / "runs", "--base", tmp_path / "runs", "--steps", "100000",
                   "--out", tmp_path / "out", "--reps", 20)  # fmt: skip
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "out" / "anchor.md").read_text()
    assert "| 100,000 | uniform: base | 10 |" in text and "200,000" not in text
    assert (tmp_path / "out" / "critic_loss.png").stat().st_size > 0


def test_a_run_without_critic_losses_gets_n_a(tmp_path):
    path = write_run(tmp_path / "field", 1, np.arange(5000, 100_001, 5000), np.ones(20), 100_000)
    with open(os.path.join(path, "progress.csv"), "w") as f:
        f.write("global_step,sps\n1000,100.0\n")
    pools, refused = anchor.pool_by_setting(
        [str(tmp_path / "field")], str(tmp_path / "field"), None
    )
    assert not refused and np.isnan(anchor.largest_critic_loss(pools[ENV]["uniform: base"], 50_000))
    lines = anchor.base_tables(pools, [50_000], reps=20, seed=0)
    assert [line for line in lines if line.startswith("| 50,000 |")][0].endswith("| n/a | n/a |")
