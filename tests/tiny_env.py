"""A tiny deterministic environment for testing how the scripts store transitions.

Importing this module registers ``TinyChain-v0`` (and ``tiny/TinyChain-v0``, the same with a
namespace) with gymnasium.

* Observation: ``[episode, t]`` (float32), where ``episode`` counts resets of this
  env instance (the first episode is 0) and ``t`` is the step within the episode.
* Action: Box of shape (1,) in [-1, 1]; ``SKEWED_ENV_ID`` has the asymmetric bounds
  ``SKEWED_BOUNDS``, to tell a scaling by the half range from one by the bounds.
* Reward: ``t_after_step + REWARD_ACTION_SCALE * clip(action, low, high)``, so a stored
  reward can be checked against the stored next observation and action.
* Even-numbered episodes *terminate* (terminated=True) when t reaches
  ``TERMINATE_AT``; odd-numbered episodes never terminate and are *truncated* by
  the TimeLimit wrapper after ``MAX_EPISODE_STEPS`` steps.
"""

import gymnasium as gym
import numpy as np

ENV_ID = "TinyChain-v0"
NAMESPACED_ENV_ID = "tiny/TinyChain-v0"  # the same, with a namespace (a slash in the id)
SKEWED_ENV_ID = "TinyChainSkewed-v0"
SKEWED_BOUNDS = (-0.5, 2.0)
TERMINATE_AT = 3
MAX_EPISODE_STEPS = 5
REWARD_ACTION_SCALE = 0.5


def episode_terminates(episode: int) -> bool:
    return episode % 2 == 0


def episode_end_t(episode: int) -> int:
    """The t of the last observation of an episode (terminal or truncated)."""
    return TERMINATE_AT if episode_terminates(episode) else MAX_EPISODE_STEPS


class TinyChainEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, render_mode=None, low=-1.0, high=1.0):
        self.observation_space = gym.spaces.Box(0.0, 1e6, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(low, high, shape=(1,), dtype=np.float32)
        self.low, self.high = low, high
        self.render_mode = render_mode
        self.episode = -1
        self.t = 0

    def _obs(self):
        return np.array([self.episode, self.t], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], self.low, self.high))
        self.t += 1
        reward = float(self.t) + REWARD_ACTION_SCALE * a
        terminated = episode_terminates(self.episode) and self.t == TERMINATE_AT
        return self._obs(), reward, terminated, False, {}


for env_id in (ENV_ID, NAMESPACED_ENV_ID):
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=TinyChainEnv, max_episode_steps=MAX_EPISODE_STEPS)
if SKEWED_ENV_ID not in gym.registry:
    low, high = SKEWED_BOUNDS
    gym.register(
        id=SKEWED_ENV_ID,
        entry_point=TinyChainEnv,
        max_episode_steps=MAX_EPISODE_STEPS,
        kwargs={"low": low, "high": high},
    )
