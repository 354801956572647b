"""Environments that break the rules a training script relies on, one rule each.

Importing this module registers them with gymnasium, so a script run with
``--env-id faulty_envs:<id>`` (and this folder on PYTHONPATH) imports it and finds them:

* ``Raises-v0``: the constructor raises.
* ``NoRenderMode-v0``: the constructor takes no ``render_mode`` (a valid env otherwise).
* ``WrongShape-v0``: observations of shape (4,) from a space that declares (3,).
* ``EmptyAction-v0``: an action space of shape (0,).
* ``NaNReward-v0``, ``NaNObservation-v0``: a NaN reward, or observation, at step ``FAULT_AT``
  of the environment's life (counted over its episodes).
* ``HugeReward-v0``: every reward is ``HUGE``: finite, but its square overflows float32, so
  the critic's loss is infinite from its first update.
"""

import gymnasium as gym
import numpy as np

FAULT_AT = 50  # the environment step (1-based, over all episodes) that goes wrong
HUGE = 1e30
EPISODE_STEPS = 25


class Point(gym.Env):
    """A point on a line pushed by its action; ends by its time limit only."""

    metadata = {"render_modes": []}

    def __init__(self, render_mode=None, fault=None, obs_size=3, action_size=1):
        self.observation_space = gym.spaces.Box(-10.0, 10.0, shape=(3,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(action_size,), dtype=np.float32)
        self.fault, self.obs_size, self.steps, self.x = fault, obs_size, 0, 0.0

    def observation(self):
        return np.full(self.obs_size, self.x, dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1, 1))
        return self.observation(), {}

    def step(self, action):
        self.steps += 1
        self.x = float(np.clip(self.x + 0.1 * np.sum(action), -10, 10))
        obs, reward = self.observation(), -abs(self.x)
        if self.steps == FAULT_AT and self.fault == "nan_reward":
            reward = float("nan")
        if self.steps == FAULT_AT and self.fault == "nan_observation":
            obs[0] = np.nan
        if self.fault == "huge_reward":
            reward = HUGE
        return obs, reward, False, False, {}


class Raises(gym.Env):
    def __init__(self, render_mode=None):
        raise RuntimeError("the simulator's licence has expired")


class NoRenderMode(Point):
    def __init__(self):  # no render_mode: gymnasium must not pass one
        super().__init__()


def register(env_id, entry_point, **kwargs):
    gym.register(env_id, entry_point=entry_point, max_episode_steps=EPISODE_STEPS, kwargs=kwargs)


register("Raises-v0", Raises)
register("NoRenderMode-v0", NoRenderMode)
register("WrongShape-v0", Point, obs_size=4)
register("EmptyAction-v0", Point, action_size=0)
register("NaNReward-v0", Point, fault="nan_reward")
register("NaNObservation-v0", Point, fault="nan_observation")
register("HugeReward-v0", Point, fault="huge_reward")
