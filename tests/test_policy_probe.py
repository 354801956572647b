"""Tests of plots/policy_probe.py: the saturation measures, the reward parts, the episodes it
plays, and its bad-input exits. Actors with hand-set output biases make every action known."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import tiny_env  # registers TinyChain-v0 and TinyChainSkewed-v0
from ddpg_uniform import Actor, evaluate, make_env

from plots import policy_probe

REPO = Path(__file__).resolve().parent.parent


def save_run(folder, env_id, seed, biases=None, hidden=None):
    """A run folder with config.json and a model.pt whose actor outputs tanh(biases) when given
    biases (its last layer's weights zeroed), or a freshly initialised actor otherwise; with
    hidden, the actor has those layer sizes and config.json records them."""
    folder.mkdir(parents=True, exist_ok=True)
    env = make_env(env_id, seed)
    torch.manual_seed(seed)
    space = env.action_space
    actor = Actor(env.observation_space.shape[0], space.low, space.high, hidden or (400, 300))
    env.close()
    if biases is not None:
        with torch.no_grad():
            actor.fc_mu.weight.zero_()
            actor.fc_mu.bias.copy_(torch.tensor(biases, dtype=torch.float32))
    config = {"env_id": env_id, "seed": seed}  # a config.json from before the network flags
    if hidden:
        config.update(hidden_1=hidden[0], hidden_2=hidden[1])
    (folder / "config.json").write_text(json.dumps(config))
    torch.save({"actor": actor.state_dict(), "qf": {}}, folder / "model.pt")
    return actor


# tanh of these: +1, -1, 0.995, 0.98, tanh(0.5) = 0.462, 0 on HalfCheetah's six actions
CHEETAH_BIASES = [10.0, -10.0, math.atanh(0.995), math.atanh(0.98), 0.5, 0.0]


def test_saturation_share_and_mean_abs_action(tmp_path):
    save_run(tmp_path, "HalfCheetah-v5", 3, CHEETAH_BIASES)
    actions = np.tanh(np.array(CHEETAH_BIASES, dtype=np.float32))
    at_one_percent = policy_probe.probe(str(tmp_path), 1, 0.01)
    assert at_one_percent["share of actions within 0.01 of a bound"] == pytest.approx(3 / 6)
    assert at_one_percent["mean |action| (bounds at ±1)"] == pytest.approx(
        np.abs(actions).mean(), rel=1e-5
    )
    at_three_percent = policy_probe.probe(str(tmp_path), 1, 0.03)
    assert at_three_percent["share of actions within 0.03 of a bound"] == pytest.approx(4 / 6)


def test_an_actor_of_other_layer_sizes_loads_by_its_config(tmp_path):
    save_run(tmp_path, "HalfCheetah-v5", 3, CHEETAH_BIASES, hidden=(32, 24))
    result = policy_probe.probe(str(tmp_path), 1, 0.01)
    assert result["share of actions within 0.01 of a bound"] == pytest.approx(3 / 6)


def test_reward_parts_are_halfcheetahs_and_sum_to_the_return(tmp_path):
    save_run(tmp_path, "HalfCheetah-v5", 3, CHEETAH_BIASES)
    result = policy_probe.probe(str(tmp_path), 2, 0.01)
    actions = np.tanh(np.array(CHEETAH_BIASES, dtype=np.float32))
    assert result["episode length"] == 1000
    # HalfCheetah-v5's control cost: -0.1 Σ a² per step, the same action every step
    assert result["reward_ctrl"] == pytest.approx(-0.1 * np.sum(actions**2) * 1000, rel=1e-4)
    assert result["return"] == pytest.approx(result["reward_ctrl"] + result["reward_forward"])


def test_actions_are_rescaled_by_asymmetric_bounds(tmp_path):
    low, high = tiny_env.SKEWED_BOUNDS
    scaled = policy_probe.on_tanh_scale(
        np.array([low, high, (low + high) / 2, high - 0.25]), low, high
    )
    np.testing.assert_allclose(scaled, [-1, 1, 0, 1 - 0.25 / ((high - low) / 2)])
    for bias, share, mean_abs in [(10.0, 1.0, 1.0), (-10.0, 1.0, 1.0), (0.0, 0.0, 0.0)]:
        save_run(tmp_path, tiny_env.SKEWED_ENV_ID, 0, [bias])
        result = policy_probe.probe(str(tmp_path), 2, 0.01)
        assert result["share of actions within 0.01 of a bound"] == share
        assert result["mean |action| (bounds at ±1)"] == pytest.approx(mean_abs, abs=1e-6)


def test_plays_the_first_episodes_of_the_evaluation_environment(tmp_path):
    """The run's evaluation environment is seeded seed + 1; the probe's episodes are its first."""
    actor = save_run(tmp_path, "HalfCheetah-v5", 4)
    eval_env = make_env("HalfCheetah-v5", 4 + 1)
    expected = evaluate(actor, eval_env, 2, torch.device("cpu")).mean()
    eval_env.close()
    assert policy_probe.probe(str(tmp_path), 2, 0.01)["return"] == pytest.approx(expected)


def run_probe(*args):
    return subprocess.run(
        [sys.executable, "-m", "plots", "policy-probe", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )


def test_prints_every_measure(tmp_path):
    save_run(tmp_path, "InvertedPendulum-v5", 0, [0.0])
    result = run_probe(tmp_path, "--episodes", 1)
    assert result.returncode == 0, result.stderr
    assert "InvertedPendulum-v5, 1 noise-free episodes" in result.stdout
    assert "share of actions within 0.01 of a bound: 0.000" in result.stdout


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    """One good run folder and one of each kind of broken one."""
    root = tmp_path_factory.mktemp("bad_runs")
    for name in ["ok", "nomodel", "noconfig", "garbage", "other"]:
        save_run(root / name, "InvertedPendulum-v5", 0)
    (root / "nomodel" / "model.pt").unlink()
    (root / "noconfig" / "config.json").unlink()
    (root / "garbage" / "model.pt").write_text("not a checkpoint")
    (root / "other" / "config.json").write_text('{"env_id": "Hopper-v5", "seed": 0}')
    return root


@pytest.mark.parametrize(
    "case, args, message",
    [
        ("no folder", ["{tmp}/absent"], "no such folder"),
        ("no model", ["{tmp}/nomodel"], "cannot load the actor from model.pt"),
        (
            "no config",
            ["{tmp}/noconfig"],
            "cannot read env_id and seed from config.json",
        ),
        ("not a model", ["{tmp}/garbage"], "cannot load the actor from model.pt"),
        ("other task", ["{tmp}/other"], "does not fit Hopper-v5's spaces"),
        ("episodes", ["{tmp}/ok", "--episodes", "0"], "--episodes 0"),
        ("tol", ["{tmp}/ok", "--tol", "1"], "--tol 1.0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(bad_runs, case, args, message):
    result = run_probe(*[arg.format(tmp=bad_runs) for arg in args])
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert message in result.stderr
