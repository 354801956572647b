"""Tests of the watcher (`python watch RUN_DIR`): it plays a run's saved actor on the run's task.

The actors here are the scripts' own `Actor`, saved as `--save-model` saves it, with sizes
other than the defaults (the watcher reads them from the state_dict) and on a task with
asymmetric action bounds whose reward depends on the action, so a wrong forward pass or a wrong
rescaling onto the bounds changes the returns the watcher prints.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import ddpg_uniform
import tiny_env

REPO = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent
SKEWED = f"tiny_env:{tiny_env.SKEWED_ENV_ID}"


def save_run(folder, env_id, seed, obs_dim=None, hidden=(24, 16)):
    """A run folder as `--save-model` leaves it: config.json and model.pt of a random actor."""
    env = gym.make(env_id)
    obs_dim = obs_dim or env.observation_space.shape[0]
    torch.manual_seed(seed)
    actor = ddpg_uniform.Actor(obs_dim, env.action_space.low, env.action_space.high, hidden, 0.5)
    qf = ddpg_uniform.QNetwork(obs_dim, env.action_space.shape[0], hidden)
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"env_id": env_id, "seed": seed}))
    torch.save({"actor": actor.state_dict(), "qf": qf.state_dict()}, folder / "model.pt")
    return actor


def watch(*args, cwd):
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL="egl", PYTHONPATH=str(TESTS))
    command = [sys.executable, str(REPO / "watch"), *map(str, args)]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def returns_by_hand(actor, env_id, seed, episodes):
    """The script's actor, noise-free, on episodes whose first reset is seeded."""
    env, returns = gym.make(env_id), []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        total, done = 0.0, False
        while not done:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


def printed_returns(stdout):
    return [float(x) for x in re.findall(r"^episode \d+: return (\S+) in \d+ steps$", stdout, re.M)]


def test_watch_prints_the_returns_of_the_saved_actor(tmp_path):
    actor = save_run(tmp_path / "run", SKEWED, seed=4)
    out = watch(tmp_path / "run", "--episodes", 3, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    expected = returns_by_hand(actor, SKEWED, 5, 3)  # the run's seed + 1, as its evaluations
    np.testing.assert_allclose(printed_returns(out.stdout), expected, atol=1e-3)
    assert len(set(np.round(expected, 3))) == 3  # test design: the episodes differ
    assert f"seed 5: mean return {np.mean(expected):.3f} over 3 episodes" in out.stdout
    out = watch(tmp_path / "run", "--seed", 11, cwd=tmp_path)
    assert out.returncode == 0 and "seed 11: mean return" in out.stdout, out.stderr


def test_watch_records_a_video_of_each_episode(tmp_path):
    save_run(tmp_path / "run", "InvertedPendulum-v5", seed=1)
    out = watch(tmp_path / "run", "--episodes", 2, "--video", tmp_path / "videos", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 2 and all(v.stat().st_size > 0 for v in videos), videos


@pytest.mark.parametrize("case", ["no-folder", "no-model", "other-task", "episodes-zero"])
def test_watch_bad_input_is_one_line(case, tmp_path):
    run = tmp_path / "run"
    if case == "no-model":
        save_run(run, SKEWED, seed=1)
        (run / "model.pt").unlink()
    elif case in ("other-task", "episodes-zero"):
        save_run(run, "InvertedPendulum-v5", seed=1, obs_dim=5)  # the task has 4 observations
    extra = ["--episodes", "0"] if case == "episodes-zero" else []
    out = watch(run, *extra, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("watch: error: "), out.stderr
    expected = {
        "no-folder": "no such folder",
        "no-model": "no actor in model.pt",
        "other-task": "maps 5 observations to 1 actions; InvertedPendulum-v5 has 4 and 1",
        "episodes-zero": "--episodes must be >= 1",
    }
    assert expected[case] in lines[0]
    assert out.stdout == ""
