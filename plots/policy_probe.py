"""What a trained actor does: how often it acts at the bounds, and where its return comes from.

    python ddpg_uniform.py --env-id HalfCheetah-v5 --seed 2 --total-timesteps 60000 \\
        --eval-every 5000 --save-model --runs-dir /tmp/probe
    python -m plots policy-probe /tmp/probe/HalfCheetah-v5__ddpg_uniform__2__*/

It loads the run folder's model.pt (written by `--save-model`) and config.json, plays
`--episodes` noise-free episodes with the actor on a fresh environment seeded `seed + 1` (as the
run's evaluation environment was; its first episodes, not the ones of the run's last
evaluation), and prints, averaged over the episodes:

- the return, and its parts as the environment reports them in `info` (every `reward_*` key:
  on HalfCheetah-v5 `reward_forward` and `reward_ctrl`, the latter -0.1 Σ a² per step);
- the share of action components within `--tol` of a bound, measured on the tanh scale
  (action rescaled so the bounds are -1 and +1), and the mean |action| on that scale.

A tanh actor that has learned to push every action to ±1 shows a share near 1; on
HalfCheetah-v5 that alone costs 0.1 · 6 = 0.6 per step, -600 over a 1,000-step episode.

Bad input (no such folder, no readable config.json or model.pt, a model of another task,
`--episodes` below 1, `--tol` outside [0, 1)) prints one line on stderr and exits with code 2.
"""

import json
import os
import pickle

import numpy as np
import torch
import torch.nn.functional as F

from plots import cli, envs


def load_actor_state(run_dir):
    """The actor's state_dict from run_dir/model.pt."""
    try:
        state = torch.load(os.path.join(run_dir, "model.pt"), map_location="cpu", weights_only=True)
        return state["actor"]
    except (OSError, KeyError, TypeError, RuntimeError, EOFError, pickle.UnpicklingError) as error:
        cli.fail(f"{run_dir}: cannot load the actor from model.pt ({type(error).__name__})")


def actor_from(state, obs_dim, action_dim):
    """The policy of the scripts' Actor from its state_dict, as a function of one observation:
    relu, relu, tanh, scaled and shifted onto the action box (its buffers action_scale and
    action_bias). None where the state does not fit the spaces."""
    layers = [(state[f"{name}.weight"], state[f"{name}.bias"]) for name in ("fc1", "fc2", "fc_mu")]
    if layers[0][0].shape[1] != obs_dim or layers[2][0].shape[0] != action_dim:
        return None

    def act(obs):
        x = torch.as_tensor(obs, dtype=torch.float32)
        with torch.no_grad():
            x = F.relu(F.linear(x, *layers[0]))
            x = F.relu(F.linear(x, *layers[1]))
            x = torch.tanh(F.linear(x, *layers[2]))
            return (x * state["action_scale"] + state["action_bias"]).numpy()

    return act


def on_tanh_scale(actions, low, high):
    """Actions mapped from [low, high] onto [-1, 1], the range of the actor's tanh."""
    return (actions - (high + low) / 2) / ((high - low) / 2)


def probe(run_dir, episodes, tol):
    """{measure: mean over the episodes} for the actor saved in run_dir."""
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            config = json.load(f)
        env_id, seed = config["env_id"], int(config["seed"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        cli.fail(f"{run_dir}: cannot read env_id and seed from config.json ({error})")
    state = load_actor_state(run_dir)  # before the environment: MuJoCo may print warnings
    env = envs.make(env_id, seed + 1)
    try:
        actor = actor_from(state, env.observation_space.shape[0], env.action_space.shape[0])
    except (KeyError, IndexError, TypeError, AttributeError):
        actor = None
    if actor is None:
        cli.fail(f"{run_dir}: model.pt's actor does not fit {env_id}'s spaces")
    returns, parts, scaled = [], [], []
    for _ in range(episodes):
        episode_return, episode_parts, actions = envs.play(env, actor)
        returns.append(episode_return)
        parts.append(episode_parts)
        scaled.append(on_tanh_scale(actions, env.action_space.low, env.action_space.high))
    env.close()
    lengths = [len(episode) for episode in scaled]
    scaled = np.concatenate(scaled)
    result = {"env_id": env_id, "episodes": episodes, "return": np.mean(returns)}
    for key in sorted(set().union(*parts)):
        result[key] = np.mean([episode.get(key, 0.0) for episode in parts])
    result["episode length"] = np.mean(lengths)
    result[f"share of actions within {tol:g} of a bound"] = np.mean(np.abs(scaled) >= 1 - tol)
    result["mean |action| (bounds at ±1)"] = np.mean(np.abs(scaled))
    return result


def main(argv):
    parser = cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a run folder holding config.json and model.pt")
    parser.add_argument("--episodes", type=int, default=5, help="noise-free episodes to play")
    parser.add_argument("--tol", type=float, default=0.01, help="how near a bound counts as at it")
    args = parser.parse_args(argv)
    if not os.path.isdir(args.run_dir):
        cli.fail(f"{args.run_dir}: no such folder")
    if args.episodes < 1:
        cli.fail(f"--episodes {args.episodes}: give at least 1")
    if not 0 <= args.tol < 1:
        cli.fail(f"--tol {args.tol}: give a value in [0, 1)")
    torch.set_num_threads(1)
    result = probe(args.run_dir, args.episodes, args.tol)
    print(f"{result.pop('env_id')}, {result.pop('episodes')} noise-free episodes, their mean:")
    for key, value in result.items():
        print(f"  {key}: {value:,.3f}")
