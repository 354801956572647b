"""The environments of a run, made as the training scripts make them, and one episode played in
one: what the tools that replay a run's evaluations (corner_policy, policy_probe) share.

The scripts' `make_env` seeds an environment once, `env.reset(seed=seed)`, so that the episodes
to come follow from the seed, and seeds its action space too; the evaluation environment of a
run is made with `seed + 1`. A tool that makes it the same way plays the same episodes."""

import gymnasium as gym
import numpy as np

from plots import cli


def make(env_id, seed):
    """The environment as the scripts' make_env(env_id, seed) makes it (no video); a task that
    cannot be made fails with one line."""
    try:
        env = gym.make(env_id)
    except (gym.error.Error, ImportError, TypeError, ValueError) as error:
        cli.fail(f"{env_id}: {str(error).splitlines()[0] if str(error) else type(error).__name__}")
    env.reset(seed=seed)  # seeds the episodes to come; later resets continue its generator
    env.action_space.seed(seed)
    return env


def check_box(env_id):
    """Fail with one line unless env_id has 1-D Box observation and action spaces (DDPG's)."""
    env = make(env_id, 0)
    spaces = env.observation_space, env.action_space
    env.close()
    if not all(isinstance(s, gym.spaces.Box) and len(s.shape) == 1 for s in spaces):
        cli.fail(f"{env_id}: DDPG needs 1-D Box observation and action spaces, got {spaces}")


def play(env, act, obs=None):
    """One episode from the environment's next reset (or from `obs`, where the caller has just
    reset it), act(obs) giving each action: (its return, summed as the scripts' evaluate() sums
    it; the sum of each `reward_*` part of `info`; the actions, one row per step)."""
    if obs is None:
        obs, _ = env.reset()
    episode_return, parts, actions, done = 0.0, {}, [], False
    while not done:
        action = act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        episode_return += float(reward)
        for key, value in info.items():
            if key.startswith("reward_"):
                parts[key] = parts.get(key, 0.0) + float(value)
        actions.append(action)
        done = terminated or truncated
    return episode_return, parts, np.array(actions)
