"""Which of a run's evaluations were played by an actor stuck at one corner of the action box.

    python -m plots corner-policy sweep/field/Walker2d-v5__ddpg_uniform__3__*/

A tanh actor whose last layer's outputs grow past about 9 in size returns exactly its bounds in
float32, whatever the state: it plays one constant action, a corner of the action box. A run
needs no saved model to show this, because its evaluations replay: the evaluation environment is
seeded `seed + 1` and plays `eval_episodes` noise-free episodes each time. For each corner
(2^action_dim of them), this plays the episodes of every evaluation in the log with that constant
action and reports the evaluations whose logged mean return it reproduces exactly, to the last
bit. The corner's action is what the scripts' Actor computes with its last layer's weights
zeroed and its biases at ±20: tanh(±20) scaled and shifted onto the action box, in float32.

Each corner replays the evaluation environment from its seeding, episode by episode. Once one
of an evaluation's episodes returns outside the evaluation's logged minimum and maximum, the
corner cannot reproduce it, and its remaining episodes are skipped by resetting past them. That
gives the next episode the start that playing would have, on a task whose steps draw nothing from
the environment's generator (the MuJoCo tasks); each played episode checks this, and a task whose
steps draw random numbers stops the check with one line and exit code 1.

`--workers N` checks N runs at a time, one process and one thread each; the table keeps the
order of the folders given. `--out FILE` also writes the table in Markdown. Bad input (no such
folder, no readable config.json or eval.csv, a task that cannot be made, `--workers` below 1)
prints one line on stderr and exits with code 2.
"""

import itertools
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch

from plots import cli, envs
from plots.run_folders import RunError, read_columns, read_config

SATURATED = 20.0  # tanh(20) is 1.0 in float32


class StepsDrawRandomNumbers(Exception):
    """A task whose episodes cannot be skipped: its steps draw from the environment's generator."""


def read_run(run_dir):
    """(config, evaluations) of a run folder: config holds env_id, seed and eval_episodes;
    evaluations are dicts of step, mean, min and max."""
    try:
        config = read_config(run_dir)
        config = {
            "env_id": str(config["env_id"]),
            "seed": int(config["seed"]),
            "eval_episodes": int(config["eval_episodes"]),
        }
        columns = read_columns(os.path.join(run_dir, "eval.csv"))
        evaluations = [
            {"step": int(step), "mean": mean, "min": low, "max": high}
            for step, mean, low, high in zip(
                columns["global_step"],
                columns["eval_return_mean"],
                columns["eval_return_min"],
                columns["eval_return_max"],
            )
        ]
    except (RunError, OSError, ValueError, KeyError, TypeError) as error:
        cli.fail(f"{run_dir}: cannot read config.json and eval.csv ({error})")
    if not evaluations or config["eval_episodes"] < 1:
        cli.fail(f"{run_dir}: eval.csv holds no evaluation")
    return config, evaluations


def corner_action(env, signs):
    """The action of the scripts' actor saturated at `signs` (+1 or -1 per component): tanh of
    the output layer's bias, scaled and shifted onto the box as the Actor does, in float32."""
    low = torch.as_tensor(env.action_space.low, dtype=torch.float32)
    high = torch.as_tensor(env.action_space.high, dtype=torch.float32)
    saturated = torch.tanh(SATURATED * torch.tensor(signs, dtype=torch.float32))
    return (saturated * ((high - low) / 2) + (high + low) / 2).numpy()


class Replay:
    """The run's evaluation environment, made afresh: its episodes come in order, each played
    with a constant action or skipped."""

    def __init__(self, env_id, seed):
        self.env = envs.make(env_id, seed + 1)  # as the run's evaluation environment was made
        self.generator = self.env.unwrapped.np_random.bit_generator

    def skip(self):
        self.env.reset()

    def play(self, action):
        """The next episode's return with the constant action."""
        obs, _ = self.env.reset()
        at_start = self.generator.state
        episode_return, _, _ = envs.play(self.env, lambda _: action, obs)
        if self.generator.state != at_start:
            raise StepsDrawRandomNumbers(
                f"the steps of {self.env.spec.id} draw random numbers, so its episodes cannot be "
                "skipped"
            )
        return episode_return

    def close(self):
        self.env.close()


def plays_evaluation(replay, action, evaluation, episodes):
    """Whether the constant action gives the evaluation's logged mean return exactly; either way
    the environment ends past the evaluation's episodes."""
    returns = []
    for played in range(1, episodes + 1):
        returns.append(replay.play(action))
        if not evaluation["min"] <= returns[-1] <= evaluation["max"]:
            for _ in range(episodes - played):
                replay.skip()
            return False
    return np.array(returns).mean() == evaluation["mean"]  # the mean as the scripts take it


def corners_of(config, evaluations):
    """{corner signs: the steps of the evaluations it reproduces}, for the corners that reproduce
    at least one."""
    env = envs.make(config["env_id"], 0)
    action_dim = env.action_space.shape[0]
    env.close()
    found, episodes = {}, config["eval_episodes"]
    for signs in itertools.product((1, -1), repeat=action_dim):
        replay = Replay(config["env_id"], config["seed"])
        action = corner_action(replay.env, signs)
        steps = [e["step"] for e in evaluations if plays_evaluation(replay, action, e, episodes)]
        replay.close()
        if steps:
            found[signs] = steps
    return found


def rows_of(name, run):
    """The table's rows for one run, (config, evaluations): one per corner found, or one that
    says none."""
    torch.set_num_threads(1)
    config, evaluations = run
    all_steps = [evaluation["step"] for evaluation in evaluations]
    found = corners_of(config, evaluations)
    rows = [[name, *describe(signs, steps, all_steps)] for signs, steps in found.items()]
    return rows or [[name, "none", f"0 of {len(all_steps)}", "", ""]]


def rows_in_order(runs, workers):
    """Each run's rows, in the order of `runs`, checked `workers` runs at a time."""
    if workers == 1:
        yield from map(rows_of, runs, runs.values())
        return
    spawn = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked torch threads
    with ProcessPoolExecutor(workers, mp_context=spawn) as pool:
        yield from pool.map(rows_of, runs, runs.values())


def describe(signs, steps, all_steps):
    """One row: the corner, how many evaluations it plays, and from which step to the end."""
    corner = "(" + ", ".join(f"{sign:+d}" for sign in signs) + ")"
    tail = None  # the first step of the run of reproduced evaluations that ends the log
    for step in reversed(all_steps):
        if step not in steps:
            break
        tail = step
    to_the_end = f"{tail:,}" if tail is not None else "no"
    return corner, f"{len(steps)} of {len(all_steps)}", f"{steps[0]:,}", to_the_end


def main(argv):
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", help="run folders holding config.json and eval.csv")
    parser.add_argument("--out", help="also write the table to this Markdown file")
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N", help="check N runs at a time (default 1)"
    )
    args = parser.parse_args(argv)
    if args.workers < 1:
        cli.fail("--workers must be >= 1")
    runs = {}  # everything is read and checked before the first corner is played
    for run_dir in args.run_dirs:
        if not os.path.isdir(run_dir):
            cli.fail(f"{run_dir}: no such folder")
        runs[os.path.basename(os.path.normpath(run_dir))] = read_run(run_dir)
    for env_id in {config["env_id"] for config, _ in runs.values()}:
        envs.check_box(env_id)
    if args.out:
        cli.make_out(os.path.dirname(args.out) or ".")
    rows = []
    try:
        for these in rows_in_order(runs, args.workers):
            for row in these:
                print(" | ".join(row), flush=True)
                rows.append(row)
    except StepsDrawRandomNumbers as error:
        cli.fail(str(error), code=1)
    if args.out:
        header = ["run", "corner", "evaluations it plays", "first", "every one from"]
        lines = ["| " + " | ".join(header) + " |", "|---|---|---:|---:|---:|"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        cli.write_text(args.out, "\n".join(lines) + "\n")
