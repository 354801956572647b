"""Watch a trained actor: play the model.pt of a run folder on its task, print the returns, and
with --video record the episodes.

    python ddpg_per_rank.py --env-id Hopper-v5 --save-model
    python watch runs/Hopper-v5__ddpg_per_rank__1__1797857388 --episodes 3
    python watch runs/Hopper-v5__ddpg_per_rank__1__1797857388 --video videos/

(`python watch` runs this folder from the repository root; `python -m watch` too.) The task is
the run's `env_id` from config.json; the episodes are seeded `--seed`, by default the run's seed
plus one, as its evaluation environment was. The actor acts without noise, as in evaluation.

The actor is rebuilt from model.pt alone: its state_dict holds the layers of the scripts'
documented `Actor` (fc1, fc2, fc_mu, and the buffers action_scale and action_bias that map tanh's
[-1, 1] onto the action bounds), so `play` computes tanh(fc_mu(relu(fc2(relu(fc1(obs)))))) *
action_scale + action_bias from those tensors. Their shapes give the network's sizes, so no
flag of the run is needed and no training script is imported.

Without a display, videos need `MUJOCO_GL=egl` for MuJoCo tasks; it is the default here when
there is no DISPLAY. Bad input (no such folder, no readable config.json or model.pt, a model of
another task, `--episodes` below 1) prints one line on stderr and exits with code 2.
"""

import argparse
import json
import os
import pickle
import sys

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

LAYERS = ("fc1", "fc2", "fc_mu")
KEYS = [f"{layer}.{part}" for layer in LAYERS for part in ("weight", "bias")]
KEYS += ["action_scale", "action_bias"]


def bad_input(message):
    print(f"watch: error: {message}", file=sys.stderr)
    sys.exit(2)


def read_run(run_dir):
    """(config, actor state_dict) of a run folder, or exit with one line."""
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            config = json.load(f)
        env_id, seed = config["env_id"], int(config["seed"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        bad_input(f"{run_dir}: no readable config.json with env_id and seed ({error})")
    try:
        state = torch.load(os.path.join(run_dir, "model.pt"), map_location="cpu", weights_only=True)
        actor = {key: state["actor"][key].float() for key in KEYS}
    except (
        OSError,
        KeyError,
        TypeError,
        AttributeError,
        RuntimeError,
        EOFError,
        pickle.UnpicklingError,
    ) as error:
        bad_input(f"{run_dir}: no actor in model.pt (run with --save-model): {error}")
    return env_id, seed, actor


def check_shapes(actor, env, env_id):
    """Exit with one line unless the actor's input and output fit the environment's spaces."""
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    takes, gives = actor["fc1.weight"].shape[1], actor["fc_mu.weight"].shape[0]
    if (takes, gives) != (obs_dim, action_dim):
        bad_input(
            f"model.pt's actor maps {takes} observations to {gives} actions; "
            f"{env_id} has {obs_dim} and {action_dim}"
        )


def play(actor, env, seed, episodes):
    """The returns and lengths of noise-free episodes, the first reset seeded."""
    results = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        episode_return, length, done = 0.0, 0, False
        while not done:
            with torch.no_grad():
                x = torch.as_tensor(obs, dtype=torch.float32)
                x = F.relu(F.linear(x, actor["fc1.weight"], actor["fc1.bias"]))
                x = F.relu(F.linear(x, actor["fc2.weight"], actor["fc2.bias"]))
                x = torch.tanh(F.linear(x, actor["fc_mu.weight"], actor["fc_mu.bias"]))
                action = (x * actor["action_scale"] + actor["action_bias"]).numpy()
            obs, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
            episode_return += float(reward)
            length += 1
            done = terminated or truncated
        results.append((episode_return, length))
    return results


def main():
    parser = argparse.ArgumentParser(prog="watch", description=__doc__.split("\n\n")[0])
    parser.error = bad_input  # one line, as the other tools print, not the usage block
    parser.add_argument("run_dir", help="a run folder that holds config.json and model.pt")
    parser.add_argument("--episodes", type=int, default=1, help="episodes to play (default 1)")
    parser.add_argument("--seed", type=int, help="seed of the first reset (default: the run's + 1)")
    parser.add_argument("--video", metavar="DIR", help="record every episode into DIR (.mp4)")
    args = parser.parse_args()
    if args.episodes < 1:
        bad_input("--episodes must be >= 1")
    if not os.path.isdir(args.run_dir):
        bad_input(f"{args.run_dir}: no such folder")
    if args.video and "DISPLAY" not in os.environ:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before gymnasium loads MuJoCo
    env_id, seed, actor = read_run(args.run_dir)
    try:
        env = gym.make(env_id, **({"render_mode": "rgb_array"} if args.video else {}))
    except Exception as error:  # an environment is someone else's code
        bad_input(f"{env_id}: {type(error).__name__}: {error}")
    check_shapes(actor, env, env_id)
    if args.video:
        env = gym.wrappers.RecordVideo(env, args.video, episode_trigger=lambda _: True)
    seed = seed + 1 if args.seed is None else args.seed
    results = play(actor, env, seed, args.episodes)
    env.close()
    for n, (episode_return, length) in enumerate(results, start=1):
        print(f"episode {n}: return {episode_return:.3f} in {length} steps")
    mean = sum(r for r, _ in results) / len(results)
    print(f"{env_id}, seed {seed}: mean return {mean:.3f} over {len(results)} episodes")
    if args.video:
        print(f"videos: {args.video}")


if __name__ == "__main__":
    main()
