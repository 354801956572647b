"""Every formula of the training loop, redone by hand for every step of a short run.

Each script runs once on TinyChainSkewed-v0 (tests/tiny_env.py: episodes of 5 and 3 steps, one
truncated, one terminated, asymmetric action bounds), in-process, with tests/stepper.py keeping
a copy of its state before every step. For each step the test redoes the step with plain tensor
arithmetic from the copy before it and compares with the copy after it:

* acting: uniformly random actions for the first --random-steps steps, then the OU noise (x <- x - theta x + sigma N(0, 1)), its scaling by half the action range,
  the clipping to the bounds, the reset at an episode's end;
* storing: obs, action, reward, next_obs and `terminated` (never `truncated`) in slot `pos`;
* when learning starts, and one update per step after it;
* the critic's target r + gamma (1 - terminated) Q'(s', mu'(s')), its TD error, its (weighted)
  loss, the gradient with the L2 term 2 critic_l2 theta, and Adam's step;
* the actor's loss -Q(s, mu(s)) with the critic after its step, its gradient and Adam's step;
* the soft target updates theta' <- theta' + tau (theta - theta');
* PER: the beta schedule, P(i) from the stored priorities, the importance weights and their
  normalisation by the batch maximum, the new priorities |delta| (+ eps)^alpha, the running
  maximum, and the priority a new transition enters with;
* the logs: every row of progress.csv (means over each episode's updates, the replay
  diagnostics), every row of eval.csv (noise-free returns), and replay_counts.csv.

Set DDPG_SCRIPTS to a comma-separated list of script paths to check other copies of the scripts
(coursework); their file names must start with ddpg_uniform, ddpg_per_rank or
ddpg_per_proportional, which says which variant each one is.
"""

import copy
import csv
import json
import os
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import tiny_env
from stepper import run_stepwise

REPO = Path(__file__).resolve().parent.parent
DEFAULT_SCRIPTS = [REPO / f"{name}.py" for name in ("ddpg_uniform", "ddpg_per_proportional", "ddpg_per_rank")]  # fmt: skip
SCRIPTS = [Path(p) for p in os.environ.get("DDPG_SCRIPTS", "").split(",") if p] or DEFAULT_SCRIPTS

ARGS = [
    "--env-id", tiny_env.SKEWED_ENV_ID, "--seed", "3", "--total-timesteps", "48",
    "--learning-starts", "12", "--random-steps", "5", "--batch-size", "6", "--buffer-size", "20", "--eval-every", "16",
    "--eval-episodes", "2", "--ou-theta", "0.3", "--ou-sigma", "0.8", "--gamma", "0.9",
    "--tau", "0.05", "--actor-lr", "0.003", "--critic-lr", "0.002", "--critic-l2", "0.05",
    "--threads", "1", "--no-capture-video", "--no-save-model",
]  # fmt: skip
PER_ARGS = {
    "rank": ["--alpha", "0.8", "--beta0", "0.3"],
    "proportional": ["--alpha", "0.8", "--beta0", "0.3", "--eps", "0.01"],
    "uniform": [],
}
ADAM_BETAS, ADAM_EPS = (0.9, 0.999), 1e-8  # torch's defaults, which the scripts keep
TOL = {"rtol": 1e-5, "atol": 1e-6}


def variant(script):
    for name in ("uniform", "rank", "proportional"):
        if Path(script).name.startswith(f"ddpg_{'per_' if name != 'uniform' else ''}{name}"):
            return name
    raise ValueError(f"{script}: cannot tell the variant from the file name")


@pytest.fixture(scope="module", params=SCRIPTS, ids=lambda p: Path(p).stem)
def run(request, tmp_path_factory):
    """The run's snapshots, one before each step and one after the loop, and its outputs."""
    script = request.param
    cwd = tmp_path_factory.mktemp(f"formulas-{Path(script).stem}")
    snapshots, run_dir = run_stepwise(script, ARGS + PER_ARGS[variant(script)], cwd)
    return {"variant": variant(script), "snapshots": snapshots, "run_dir": run_dir}


# --------------------------------------------------------------------------- the step, by hand


def to_tensor(x):
    return torch.as_tensor(np.asarray(x), dtype=torch.float32)


def close(actual, expected, what, **tolerance):
    """Assert actual == expected within tolerance; the message names the formula (what) and
    shows the values that differ, expected against got (read by students: coursework/)."""
    actual = torch.as_tensor(actual, dtype=torch.float64)
    expected = torch.as_tensor(expected, dtype=torch.float64)
    tolerance = tolerance or TOL
    message = lambda m: f"{what}: {m}{differing_values(actual, expected, **tolerance)}"  # noqa: E731
    torch.testing.assert_close(actual, expected, **tolerance, msg=message)


def differing_values(actual, expected, rtol, atol, shown=4):
    """Lines 'at (index): expected e, got a' for the first few values outside the tolerance."""
    if actual.shape != expected.shape:
        return f"\nshape: expected {tuple(expected.shape)}, got {tuple(actual.shape)}"
    if actual.dim() == 0:
        return ""  # torch's message already shows both scalars
    differ = ~torch.isclose(actual, expected, rtol=rtol, atol=atol, equal_nan=True)
    first = [tuple(i) for i in differ.nonzero().tolist()[:shown]]
    return "".join(f"\n  at {i}: expected {expected[i]:.8g}, got {actual[i]:.8g}" for i in first)


def adam_moments(params, grads, state, weight_decay):
    """Adam's moments after one step (Kingma and Ba 2015, torch's form), weight decay added to
    the gradient: (exp_avg, exp_avg_sq, step) per parameter."""
    (b1, b2), moments = ADAM_BETAS, []
    for i, (p, g) in enumerate(zip(params, grads)):
        g = g + weight_decay * p
        old = state.get(i, {})
        m = b1 * old.get("exp_avg", torch.zeros_like(p)) + (1 - b1) * g
        v = b2 * old.get("exp_avg_sq", torch.zeros_like(p)) + (1 - b2) * g * g
        moments.append((m, v, int(old["step"]) + 1 if old else 1))
    return moments


def check_adam(name, before_params, grads, before_state, after_params, after_state, lr, wd):
    moments = adam_moments(before_params, grads, before_state["state"], wd)
    for i, (p, (m, v, step)) in enumerate(zip(after_params, moments)):
        got = after_state["state"][i]
        assert int(got["step"]) == step, f"{name} parameter {i}: Adam step count"
        close(got["exp_avg"], m, f"{name} parameter {i}: Adam's first moment (the gradient)")
        close(
            got["exp_avg_sq"],
            v,
            f"{name} parameter {i}: Adam's second moment",
            rtol=1e-4,
            atol=1e-10,
        )
        # The step from the moments Adam holds: where the L2 term nearly cancels the gradient,
        # m / sqrt(v) amplifies float32 rounding of the gradient, which the checks above bound.
        m_hat = got["exp_avg"] / (1 - ADAM_BETAS[0] ** step)
        v_hat = got["exp_avg_sq"] / (1 - ADAM_BETAS[1] ** step)
        e = before_params[i] - lr * m_hat / (v_hat.sqrt() + ADAM_EPS)
        close(p, e, f"{name} parameter {i} after Adam's step", rtol=1e-5, atol=1e-7)


def rank_probabilities(priorities, alpha):
    """P(i) = rank(i)^-alpha / sum_k k^-alpha; rank 1 the largest float32 priority, ties to the
    smaller slot."""
    priorities = np.asarray(priorities, dtype=np.float32).astype(np.float64)
    order = np.lexsort((np.arange(priorities.size), -priorities))
    ranks = np.empty(priorities.size)
    ranks[order] = np.arange(1, priorities.size + 1)
    weights = ranks**-alpha
    return weights / weights.sum()


def sampling_probabilities(rb, kind, args):
    """P(i) of every stored slot, from what the priority structure holds: |delta| (rank-based)
    or p^alpha = (|delta| + eps)^alpha (proportional)."""
    priorities = np.asarray(rb.priorities[np.arange(len(rb))], dtype=np.float64)
    if kind == "rank":
        return rank_probabilities(priorities, args.alpha)
    return priorities / priorities.sum()


def random_actions(low, high, seed, n):
    """The first n draws of a Box over [low, high] seeded with seed: the warm-up actions."""
    box = gym.spaces.Box(float(low), float(high), shape=(1,), dtype=np.float32)
    box.seed(seed)
    return [box.sample() for _ in range(n)]


def redo_step(before, after, kind, record):
    """Redo one step from `before`; assert that `after` holds its results. Appends what the
    step's update logged (by hand) to record."""
    args, step = before["args"], before["step"]
    low, high = (np.asarray(b, dtype=np.float64) for b in tiny_env.SKEWED_BOUNDS)

    if step < args.random_steps:
        # Warm-up: the action space's own draw (seeded with --seed), and the OU noise rests.
        x = before["noise"].state
        action = random_actions(low, high, args.seed, args.random_steps)[step]
        close(after["action"], action, f"step {step}: the warm-up action (uniform, --random-steps)")
    else:
        # Act: x <- x - theta x + sigma N(0, 1) with the noise's own generator, scaled by half
        # the action range, added to the deterministic action, clipped to the bounds.
        rng = copy.deepcopy(before["noise"].rng)
        x = before["noise"].state - args.ou_theta * before["noise"].state
        x = x + args.ou_sigma * rng.normal(size=before["noise"].size)
        with torch.no_grad():
            mu = before["actor"](to_tensor(before["obs"])).numpy().astype(np.float64)
        action = np.clip(mu + (high - low) / 2 * x, low, high)
        close(
            after["action"], action, f"step {step}: the action (policy + scaled OU noise, clipped)"
        )
    ended = bool(after["terminated"] or after["truncated"])
    close(after["noise"].state, np.zeros_like(x) if ended else x, f"step {step}: the OU state")

    # Store: slot pos gets (obs, action, reward, next_obs, terminated).
    slot, rb = before["rb"].pos, after["rb"]
    close(rb.observations[slot], before["obs"], f"step {step}: stored obs")
    close(rb.actions[slot], after["action"], f"step {step}: stored action")
    close(rb.rewards[slot], after["reward"], f"step {step}: stored reward")
    close(rb.next_observations[slot], after["next_obs"], f"step {step}: stored next_obs")
    assert rb.terminations[slot] == float(after["terminated"]), f"step {step}: stored termination"
    expected_obs = [before["obs"][0] + 1, 0] if ended else after["next_obs"]
    close(after["obs"], expected_obs, f"step {step}: the next step's observation")

    updates = len(after["qf_optimizer"]["state"]) and int(after["qf_optimizer"]["state"][0]["step"])
    learning = step + 1 >= args.learning_starts
    assert updates == max(0, step + 2 - args.learning_starts), f"step {step}: number of updates"
    if not learning:
        for name in ("actor", "qf", "actor_target", "qf_target"):
            for p, q in zip(before[name].parameters(), after[name].parameters()):
                assert torch.equal(p, q), f"step {step}: {name} changed before learning starts"
        return
    record["steps"].append(step)

    # The batch: the buffer's own draw (its generator, after this step's transition is stored).
    rb_then = copy.deepcopy(before["rb"])
    rb_then.add(before["obs"], after["action"], after["reward"], after["next_obs"], after["terminated"])  # fmt: skip
    beta = (
        args.beta0 + (1 - args.beta0) * step / args.total_timesteps if kind != "uniform" else None
    )
    indices = rb_then.sample(args.batch_size, beta)[-1] if beta is not None else rb_then.sample(args.batch_size)[1]  # fmt: skip
    np.testing.assert_array_equal(after["indices"], indices, err_msg=f"step {step}: sampled slots")
    batch = after["batch"]
    record["terminal"] += int(batch.terminations.sum())
    ends = batch.next_observations[:, 1] == tiny_env.MAX_EPISODE_STEPS
    record["truncated"] += int((ends & (batch.terminations == 0)).sum())
    for field in ("observations", "actions", "rewards", "next_observations", "terminations"):
        close(getattr(batch, field), getattr(rb, field)[indices], f"step {step}: batch.{field}")
    if beta is not None:
        close(after["beta"], beta, f"step {step}: beta = beta0 + (1 - beta0) t / T")
        probabilities = sampling_probabilities(rb_then, kind, args)[indices]
        weights = (len(rb_then) * probabilities) ** -beta
        weights = weights / weights.max()
        close(after["weights"], weights, f"step {step}: importance weights (N P)^-beta / max")
        weights = to_tensor(weights)
    else:
        weights = torch.ones(args.batch_size)

    # The critic: target from the target networks, TD error, loss, gradient + L2, Adam.
    obs, actions = batch.observations, batch.actions
    with torch.no_grad():
        next_q = before["qf_target"](batch.next_observations, before["actor_target"](batch.next_observations))  # fmt: skip
        target = batch.rewards + args.gamma * (1.0 - batch.terminations) * next_q
    close(
        after["target_q"], target, f"step {step}: critic target r + gamma (1 - d) Q'(s', mu'(s'))"
    )
    qf = copy.deepcopy(before["qf"])
    td_error = target - qf(obs, actions)
    close(after["td_error"], td_error, f"step {step}: TD error")
    qf_loss = (weights * td_error.pow(2)).mean()
    close(after["qf_loss"], qf_loss, f"step {step}: critic loss mean(w delta^2)")
    grads = torch.autograd.grad(qf_loss, list(qf.parameters()))
    check_adam(
        f"step {step}: critic", [p.detach() for p in before["qf"].parameters()], grads,
        before["qf_optimizer"], list(after["qf"].parameters()), after["qf_optimizer"],
        args.critic_lr, 2 * args.critic_l2,
    )  # fmt: skip

    # The actor: -Q(s, mu(s)) with the critic after its step, Adam without weight decay.
    actor = copy.deepcopy(before["actor"])
    actor_loss = -after["qf"](obs, actor(obs)).mean()
    close(after["actor_loss"], actor_loss, f"step {step}: actor loss -mean Q(s, mu(s))")
    grads = torch.autograd.grad(actor_loss, list(actor.parameters()))
    check_adam(
        f"step {step}: actor", [p.detach() for p in before["actor"].parameters()], grads,
        before["actor_optimizer"], list(after["actor"].parameters()), after["actor_optimizer"],
        args.actor_lr, 0.0,
    )  # fmt: skip

    # Soft target updates, toward the networks after their steps.
    for target_name, online_name in (("actor_target", "actor"), ("qf_target", "qf")):
        pairs = zip(before[target_name].parameters(), after[online_name].parameters())
        for i, ((old, online), new) in enumerate(zip(pairs, after[target_name].parameters())):
            close(new, old + args.tau * (online - old), f"step {step}: {target_name} {i} soft update", rtol=1e-6, atol=1e-7)  # fmt: skip

    # PER: the new priorities (of repeated slots, the last write), the running maximum, and the
    # priority this step's transition entered with.
    # The priorities come from the script's own TD errors, checked above to within rounding: a
    # TD error near 0 is the difference of two values near Q, so its relative rounding error is
    # large, and the formulas below are pinned exactly.
    abs_td = after["td_error"].abs().numpy().astype(np.float64)
    if kind != "uniform":
        eps = args.eps if kind == "proportional" else 0.0
        last = {int(i): p for i, p in zip(indices, abs_td + eps)}
        for i, p in last.items():
            expected = p**args.alpha if kind == "proportional" else np.float32(p)
            close(rb.priorities[i], expected, f"step {step}: priority of slot {i}", rtol=1e-5, atol=0)  # fmt: skip
        expected_max = max(before["rb"].max_priority, *(abs_td + eps))
        close(
            rb.max_priority, expected_max, f"step {step}: running max priority", rtol=1e-6, atol=0
        )
        if slot not in last:
            entered = before["rb"].max_priority
            entered = entered**args.alpha if kind == "proportional" else np.float32(entered)
            close(rb.priorities[slot], entered, f"step {step}: a new transition's priority", rtol=1e-6, atol=0)  # fmt: skip
        record["weights"].append(weights.numpy().astype(np.float64))
        record["beta"].append(beta)
        record["max_priority"].append(rb.max_priority)
    record["indices"].append(np.asarray(indices))
    record["qf_loss"].append(float(qf_loss.detach()))
    record["actor_loss"].append(float(actor_loss.detach()))
    record["q_value"].append(float((target - td_error).detach().mean()))
    record["abs_td"].append(float(abs_td.mean()))


@pytest.fixture(scope="module")
def redone(run):
    """Every step redone by hand (the assertions run here, once per script)."""
    kind, snapshots = run["variant"], run["snapshots"]
    record = {key: [] for key in ("steps", "indices", "weights", "beta", "max_priority")}
    record |= {key: [] for key in ("qf_loss", "actor_loss", "q_value", "abs_td")}
    record |= {"terminal": 0, "truncated": 0}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the script ran (--threads 1): the same order of float sums
    torch.set_flush_denormal(True)  # as the script ran
    try:
        for before, after in zip(snapshots[:-1], snapshots[1:]):
            redo_step(before, after, kind, record)
    finally:
        torch.set_num_threads(threads)
        torch.set_flush_denormal(False)
    return record


# --------------------------------------------------------------------------- the tests


def test_every_step_follows_the_formulas(run, redone):
    args = run["snapshots"][0]["args"]
    assert redone["steps"] == list(range(args.learning_starts - 1, args.total_timesteps))


def test_the_batches_held_terminal_and_truncated_transitions(redone):
    """Test design: the checked updates bootstrapped from both kinds of episode end."""
    assert redone["terminal"] > 0 and redone["truncated"] > 0


def test_deterministic_algorithms_are_on(run):
    assert all(s["deterministic"] for s in run["snapshots"])


def test_noise_and_replay_draw_from_independent_streams_of_the_seed(run):
    first = run["snapshots"][0]
    replay_seed, noise_seed = np.random.SeedSequence(first["args"].seed).spawn(2)
    noise_rng, replay_rng = first["noise"].rng, first["rb"].rng
    assert noise_rng.bit_generator.state == np.random.default_rng(noise_seed).bit_generator.state
    assert replay_rng.bit_generator.state == np.random.default_rng(replay_seed).bit_generator.state
    a, b = copy.deepcopy(noise_rng).random(2000), copy.deepcopy(replay_rng).random(2000)
    assert not np.array_equal(a, b)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.15  # 2000 pairs: |r| < 0.15 with p ~ 1e-11


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def cell(row, key):
    return float(row[key]) if row[key] != "" else None


def test_progress_rows_are_the_means_of_each_episodes_updates(run, redone):
    kind, snapshots = run["variant"], run["snapshots"]
    rows = read_csv(Path(run["run_dir"]) / "progress.csv")
    expected_rows, written_at = [], np.zeros(20, dtype=np.int64)
    update_of = {s: k for k, s in enumerate(redone["steps"])}
    episode_updates, episode_rewards = [], []
    for before, after in zip(snapshots[:-1], snapshots[1:]):
        step = before["step"]
        written_at[before["rb"].pos] = step
        episode_rewards.append(after["reward"])
        if step in update_of:
            k = update_of[step]
            ages = step - written_at[redone["indices"][k]]
            episode_updates.append((k, ages.mean()))
        if after["terminated"] or after["truncated"]:
            row = {"global_step": step + 1, "episodic_length": len(episode_rewards)}
            row["episodic_return"] = float(np.sum(episode_rewards))
            if episode_updates:
                ks = [k for k, _ in episode_updates]
                for key, name in (("qf_loss", "qf_loss"), ("actor_loss", "actor_loss"), ("q_value", "q_value"), ("replay_abs_td", "abs_td")):  # fmt: skip
                    row[key] = np.mean([redone[name][k] for k in ks])
                row["replay_age"] = np.mean([age for _, age in episode_updates])
                if kind != "uniform":
                    w = np.stack([redone["weights"][k] for k in ks])
                    row["mean_weight"] = w.mean()
                    row["ess"] = np.mean(w.sum(1) ** 2 / (w**2).sum(1))
            if kind != "uniform":
                row["beta"] = before["args"].beta0 + (1 - before["args"].beta0) * step / before["args"].total_timesteps  # fmt: skip
                row["max_priority"] = after["rb"].max_priority
            expected_rows.append(row)
            episode_updates, episode_rewards = [], []
    assert len(rows) == len(expected_rows) == 12  # 48 steps of episodes of 5 and 3 steps
    for n, (row, expected) in enumerate(zip(rows, expected_rows)):
        for key, value in expected.items():
            got = cell(row, key)
            assert got is not None, f"progress.csv row {n}: {key} is empty"
            message = f"progress.csv row {n} {key}: expected {value}, got {got}"
            assert np.isclose(got, value, rtol=1e-5, atol=1e-6), message
        for key in set(row) - set(expected) - {"sps"}:
            assert row[key] == "", f"progress.csv row {n}: {key} should be empty (no update)"


def test_replay_counts_file_is_the_histogram_of_replays(run, redone):
    snapshots, counts, evicted = run["snapshots"], np.zeros(20, dtype=np.int64), Counter()
    update_of = {s: k for k, s in enumerate(redone["steps"])}
    for before in snapshots[:-1]:
        step, slot = before["step"], before["rb"].pos
        if before["rb"].full:
            evicted[int(counts[slot])] += 1
        counts[slot] = 0
        if step in update_of:
            np.add.at(counts, redone["indices"][update_of[step]], 1)
    expected = evicted + Counter(counts.tolist())
    rows = read_csv(Path(run["run_dir"]) / "replay_counts.csv")
    got = {int(r["replays"]): int(r["transitions"]) for r in rows}
    assert got == dict(expected)
    args = snapshots[0]["args"]
    assert sum(k * n for k, n in got.items()) == len(redone["steps"]) * args.batch_size
    assert sum(got.values()) == args.total_timesteps  # every transition stored, counted once


def noise_free_returns(actor, env_id, seed, episodes_before, episodes):
    """Returns of the deterministic policy on the evaluation env, after episodes_before."""
    env = gym.make(env_id)
    env.reset(seed=seed)  # make_env's reset
    for _ in range(episodes_before):
        env.reset()
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        total, done = 0.0, False
        while not done:
            with torch.no_grad():
                action = actor(to_tensor(obs)).numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total, done = total + reward, terminated or truncated
        returns.append(total)
    return np.array(returns)


def test_eval_rows_are_noise_free_returns_at_their_steps(run):
    snapshots, args = run["snapshots"], run["snapshots"][0]["args"]
    rows = read_csv(Path(run["run_dir"]) / "eval.csv")
    steps = [int(r["global_step"]) for r in rows]
    assert steps == list(range(args.eval_every, args.total_timesteps + 1, args.eval_every))
    for n, (row, step) in enumerate(zip(rows, steps)):
        actor = snapshots[step]["actor"] if step < len(snapshots) - 1 else snapshots[-1]["actor"]
        returns = noise_free_returns(actor, args.env_id, args.seed + 1, n * args.eval_episodes, args.eval_episodes)  # fmt: skip
        for key, value in (("mean", returns.mean()), ("std", returns.std()), ("min", returns.min()), ("max", returns.max())):  # fmt: skip
            assert np.isclose(float(row[f"eval_return_{key}"]), value, rtol=1e-6), (step, key)


def test_config_json_records_the_flags(run):
    config = json.loads((Path(run["run_dir"]) / "config.json").read_text())
    assert config["critic_l2"] == 0.05 and config["total_timesteps"] == 48
