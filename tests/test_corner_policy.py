"""Tests of plots/corner_policy.py: from a run's evaluation log alone it finds the corner that a
saturated actor played and the evaluations it played, on a MuJoCo task and on a task whose
episodes depend on how many came before; its exits on bad input and on a task it cannot replay.
The logs are written by the scripts' own evaluate() and CsvLog, as a run writes them."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch

import tiny_env  # registers TinyChain-v0 and TinyChainSkewed-v0
from ddpg_uniform import Actor, CsvLog, evaluate, make_env

from plots import corner_policy

REPO = Path(__file__).resolve().parent.parent

EVAL_FIELDS = ["global_step", "eval_return_mean", "eval_return_std", "eval_return_min",
               "eval_return_max"]  # fmt: skip
EVERY = 1000  # steps between the logged evaluations


def actor_for(env_id, signs=None):
    """A fresh actor of the scripts' default size; with signs, saturated at that corner (its last
    layer's weights zeroed, its biases ±10: tanh(10) is 1.0 in float32)."""
    env = make_env(env_id, 0)
    torch.manual_seed(0)
    space = env.action_space
    actor = Actor(env.observation_space.shape[0], space.low, space.high)
    env.close()
    if signs is not None:
        with torch.no_grad():
            actor.fc_mu.weight.zero_()
            actor.fc_mu.bias.copy_(10.0 * torch.tensor(signs, dtype=torch.float32))
    return actor


def write_run(folder, env_id, seed, episodes, actors):
    """A run folder whose eval.csv holds one evaluation per actor, in order, each played on the
    one evaluation environment of the run (seeded seed + 1) as the scripts play it."""
    folder.mkdir(parents=True, exist_ok=True)
    config = {"env_id": env_id, "seed": seed, "eval_episodes": episodes, "eval_every": EVERY}
    (folder / "config.json").write_text(json.dumps(config))
    eval_env = make_env(env_id, seed + 1)
    log = CsvLog(str(folder / "eval.csv"), EVAL_FIELDS)
    for i, actor in enumerate(actors):
        returns = evaluate(actor, eval_env, episodes, torch.device("cpu"))
        log.write({"global_step": (i + 1) * EVERY, "eval_return_mean": returns.mean(),
                   "eval_return_std": returns.std(), "eval_return_min": returns.min(),
                   "eval_return_max": returns.max()})  # fmt: skip
    eval_env.close()
    return folder


def corners(folder):
    return corner_policy.corners_of(*corner_policy.read_run(str(folder)))


def test_finds_the_corners_and_the_evaluations_they_played_on_hopper(tmp_path):
    fresh = actor_for("Hopper-v5")
    one, other = actor_for("Hopper-v5", (1, -1, 1)), actor_for("Hopper-v5", (-1, -1, -1))
    folder = write_run(tmp_path, "Hopper-v5", 2, 3, [fresh, fresh, one, one, fresh, other])
    found = corners(folder)
    assert found == {(1, -1, 1): [3000, 4000], (-1, -1, -1): [6000]}
    steps = [EVERY * i for i in range(1, 7)]
    assert corner_policy.describe((1, -1, 1), found[1, -1, 1], steps) == (
        "(+1, -1, +1)",
        "2 of 6",
        "3,000",
        "no",
    )
    assert corner_policy.describe((-1, -1, -1), found[-1, -1, -1], steps)[1:] == (
        "1 of 6",
        "6,000",
        "6,000",
    )


def test_an_actor_that_never_saturates_plays_no_corner(tmp_path):
    folder = write_run(tmp_path, "Hopper-v5", 5, 2, [actor_for("Hopper-v5")] * 3)
    assert corners(folder) == {}


def test_skipped_episodes_keep_the_order_of_the_episodes_that_follow(tmp_path):
    """TinyChainSkewed-v0's episodes end at a length set by how many episodes came before, and
    its bounds are asymmetric, so the corners are its bounds, -0.5 and 2, not ±1."""
    env_id = tiny_env.SKEWED_ENV_ID
    up, down, fresh = actor_for(env_id, (1,)), actor_for(env_id, (-1,)), actor_for(env_id)
    folder = write_run(tmp_path, env_id, 0, 3, [up, fresh, down, up])
    assert corners(folder) == {(1,): [1000, 4000], (-1,): [3000]}


class NoisyChain(tiny_env.TinyChainEnv):
    """A task whose steps draw from the environment's generator."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward + self.np_random.normal(), terminated, truncated, info


def test_a_task_whose_steps_draw_random_numbers_stops_the_check(tmp_path, capsys, monkeypatch):
    if "NoisyTinyChain-v0" not in gym.registry:
        gym.register(id="NoisyTinyChain-v0", entry_point=NoisyChain, max_episode_steps=5)
    folder = write_run(tmp_path, "NoisyTinyChain-v0", 0, 1, [actor_for("NoisyTinyChain-v0")])
    with pytest.raises(corner_policy.StepsDrawRandomNumbers):
        corners(folder)
    with pytest.raises(SystemExit) as exit_:
        corner_policy.main([str(folder)])
    assert exit_.value.code == 1
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "draw random numbers" in captured.err
    assert captured.out == ""


def run_tool(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "plots", "corner-policy", *map(str, args)],
        capture_output=True, text=True, timeout=300, cwd=cwd or REPO,
    )  # fmt: skip


def test_command_line_prints_and_writes_the_table(tmp_path):
    run = write_run(tmp_path / "Hopper-v5__x__1__1", "Hopper-v5", 1, 1,
                    [actor_for("Hopper-v5"), actor_for("Hopper-v5", (1, 1, 1))])  # fmt: skip
    out = tmp_path / "corners.md"
    proc = run_tool(run, "--out", out)
    assert proc.returncode == 0, proc.stderr
    row = "Hopper-v5__x__1__1 | (+1, +1, +1) | 1 of 2 | 2,000 | 2,000"
    assert proc.stdout.splitlines() == [row, f"wrote {out}"]
    assert out.read_text().splitlines()[2] == f"| {row} |"


def test_workers_check_runs_side_by_side_and_keep_their_order(tmp_path):
    fresh = actor_for("Hopper-v5")
    runs = [
        write_run(tmp_path / "Hopper-v5__x__1__1", "Hopper-v5", 1, 1,
                  [fresh, actor_for("Hopper-v5", (1, 1, 1))]),
        write_run(tmp_path / "Hopper-v5__x__2__1", "Hopper-v5", 2, 1, [fresh]),
        write_run(tmp_path / "Hopper-v5__x__3__1", "Hopper-v5", 3, 1,
                  [actor_for("Hopper-v5", (-1, 1, -1)), fresh]),
    ]  # fmt: skip
    one_at_a_time = run_tool(*runs)
    side_by_side = run_tool(*runs, "--workers", "2")
    assert one_at_a_time.returncode == side_by_side.returncode == 0, side_by_side.stderr
    assert side_by_side.stdout == one_at_a_time.stdout
    assert [row.split(" | ")[:2] for row in side_by_side.stdout.splitlines()] == [
        ["Hopper-v5__x__1__1", "(+1, +1, +1)"],
        ["Hopper-v5__x__2__1", "none"],
        ["Hopper-v5__x__3__1", "(-1, +1, -1)"],
    ]


def test_workers_below_one_is_bad_input(tmp_path):
    run = write_run(tmp_path / "run", "Hopper-v5", 1, 1, [actor_for("Hopper-v5")])
    proc = run_tool(run, "--workers", "0")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and proc.stdout == ""


@pytest.mark.parametrize("case", ["no folder", "no eval.csv", "unknown task", "no evaluation"])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, case):
    good = write_run(tmp_path / "good", "Hopper-v5", 1, 1, [actor_for("Hopper-v5")])
    bad = tmp_path / "bad"
    if case != "no folder":
        bad.mkdir()
        config = {"env_id": "Hopper-v5", "seed": 1, "eval_episodes": 1}
        if case == "unknown task":
            config["env_id"] = "NoSuchTask-v0"
        (bad / "config.json").write_text(json.dumps(config))
        if case == "no evaluation":
            (bad / "eval.csv").write_text(",".join(EVAL_FIELDS) + "\n")
        elif case != "no eval.csv":
            (bad / "eval.csv").write_text((good / "eval.csv").read_text())
    out = tmp_path / "corners.md"
    proc = run_tool(good, bad, "--out", out)  # the good run first: nothing of it is written
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout == "" and not out.exists()
