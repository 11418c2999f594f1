import gymnasium as gym
import numpy as np
from gymnasium import spaces


class Point(gym.Env):
    """A point moves along a line for 10 steps; reward: the distance moved, a;
    info["speed_cost"]: a * a, which the user wants to keep small."""

    def __init__(self):
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, 0.0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        a = float(action[0])
        self.t, self.x = self.t + 1, self.x + a
        obs = np.array([self.x / 10, self.t / 10], np.float32)
        return obs, a, False, False, {"speed_cost": a * a}


gym.register("Point-v0", entry_point=Point, max_episode_steps=10)
