"""An lp3 policy in a gymnasium loop: the trained cartpole-swingup policy acting in
dm_control's cartpole-swingup (the models lp3-env loads), wrapped as a gymnasium environment.

    python gymnasium_cartpole.py [POLICY.lp3]      # prints the episode's return
"""

import sys

import gymnasium
import numpy as np
from dm_control import suite

import lp3


class CartpoleSwingup(gymnasium.Env):
    """dm_control's cartpole-swingup as a gymnasium environment (observation: cart position,
    pole angle cosine and sine, then both velocities, as lp3's task has them)."""

    def __init__(self):
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (5,), np.float64)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self, step):
        return np.concatenate([step.observation["position"], step.observation["velocity"]])

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self._env = suite.load("cartpole", "swingup", task_kwargs={"random": seed})
        return self._obs(self._env.reset()), {}

    def step(self, action):
        step = self._env.step(action)
        return self._obs(step), step.reward, False, step.last(), {}


def main():
    policy = lp3.Policy.load(sys.argv[1] if len(sys.argv) > 1 else "policies/cartpole-swingup-mpo.lp3")
    env = CartpoleSwingup()
    obs, info = env.reset(seed=1)
    total, done = 0.0, False
    while not done:
        action = policy.act(obs)  # the deterministic action, bit-identical to lp3-runtime's
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        done = terminated or truncated
    print(f"return {total:.1f}")


if __name__ == "__main__":
    main()
