"""Small Gymnasium environments for lp3's bridge tests: each convention lp3 reads, spaces it
flattens or refuses, and environments that fail on purpose."""

import os
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class Walk(gym.Env):
    """A point on a line: action a moves it by a; task reward a, info speed_cost a^2.
    Terminates when x reaches `goal` (if given), or with `short` at step 1 + seed % 4. The start
    is drawn from the seed. With a `fault`, step `at` of an episode reset with a seed of at
    least 1 fails (lp3's probe of the reward bounds resets with seed 0 and without seeds, so it
    never meets the fault); with `once` (a path) only while that file does not exist, which the
    fault creates. `fault="reset"` raises in the `at`-th such reset of the env instead. With
    `strict`, a step past the episode's end raises."""

    def __init__(self, goal=None, fault="none", at=0, fault_seed=None, short=False, strict=False, once=None):
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.goal, self.fault, self.at, self.fault_seed = goal, fault, at, fault_seed
        self.short, self.strict, self.once = short, strict, once
        self.steps, self.armed, self.length, self.ended, self.resets = 0, False, None, False, 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        wanted = self.fault_seed is None or seed == self.fault_seed
        self.steps, self.armed = 0, seed is not None and seed >= 1 and wanted
        if self.fault == "reset" and self.armed:
            self.resets += 1
            fired = self.once is not None and os.path.exists(self.once)
            if self.resets == self.at and not fired:
                if self.once is not None:
                    open(self.once, "w").close()
                raise RuntimeError("the test env's reset failed on purpose")
        self.length = 1 + seed % 4 if self.short and seed is not None else None
        self.ended = False
        self.x = float(self.np_random.uniform(-0.1, 0.1))
        return np.array([self.x, 0.0], np.float32), {}

    def step(self, action):
        if self.strict and self.ended:
            raise RuntimeError("stepped past the end of its episode")
        self.steps += 1
        if self.once is not None and self.armed and os.path.exists(self.once):
            self.armed = False
        if self.armed and self.steps == self.at and self.fault != "reset":
            if self.once is not None:
                open(self.once, "w").close()
            if self.fault == "raise":
                raise RuntimeError("the test env failed on purpose")
            if self.fault == "sleep":
                time.sleep(30)
            if self.fault == "shape":
                return np.zeros(5, np.float32), 0.0, False, False, {"speed_cost": 0.0}
            if self.fault == "text":
                return np.array(["a", "b"]), 0.0, False, False, {"speed_cost": 0.0}
            if self.fault == "nan":
                return np.array([np.nan, 0.0], np.float32), 0.0, False, False, {"speed_cost": 0.0}
            if self.fault == "exit":
                os._exit(9)
        a = float(action[0])
        self.x += a
        done = (self.goal is not None and self.x >= self.goal) or self.steps == self.length
        self.ended = done
        return np.array([self.x, a], np.float32), a, done, False, {"speed_cost": a * a}


class Point(gym.Env):
    """A constrained problem with a known optimum: for 10 steps a point moves by a in [-1, 1];
    task reward a, info speed_cost a^2. Under `sum of -speed_cost >= -2.5` the best policy
    moves at a = 0.5 every step: task 5, cost -2.5 (the front is task = sqrt(10 |cost|))."""

    def __init__(self, fault="none", at=0, fault_seed=None):
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.fault, self.at, self.fault_seed = fault, at, fault_seed

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x, self.broken = 0, 0.0, self.fault_seed is not None and seed == self.fault_seed
        return np.array([0.0, 0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        if self.broken and self.t == self.at:
            if self.fault == "nan":
                return np.array([np.nan, 0.0], np.float32), np.nan, False, False, {"speed_cost": np.nan}
            raise RuntimeError("the test env failed on purpose")
        a = float(np.clip(action[0], -1.0, 1.0))
        self.x += a
        return np.array([self.x / 10, self.t / 10], np.float32), a, False, False, {"speed_cost": a * a}


class Vector(gym.Env):
    """A vector reward with names (MO-Gymnasium's convention)."""

    reward_names = ["speed", "energy"]

    def __init__(self):
        self.observation_space = spaces.Dict({"b": spaces.Box(-1, 1, (2,)), "a": spaces.Box(-1, 1, (1,))})
        self.action_space = spaces.Box(-2.0, 2.0, (2,), np.float32)
        self.reward_space = spaces.Box(-4, 4, (2,))

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return {"a": np.array([0.5], np.float32), "b": np.array([0.1, 0.2], np.float32)}, {}

    def step(self, action):
        obs = {"a": np.array([0.5], np.float32), "b": np.array([0.1, 0.2], np.float32)}
        return obs, np.array([action[0], -action[1] ** 2], np.float32), False, False, {}


class Safety(gym.Env):
    """Safety-Gymnasium's six-value step (cost counted upward), made as Safety-Gymnasium makes
    its tasks: through this module's own `make`, with its own time limit (Gymnasium's TimeLimit
    unpacks five values)."""

    def __init__(self):
        self.spec = gym.envs.registration.EnvSpec("Safety-v0", max_episode_steps=5)
        self.t = 0
        self.observation_space = spaces.Tuple((spaces.Box(-1, 1, (1,)), spaces.Box(-1, 1, (2,))))
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return (np.array([0.3], np.float32), np.array([0.4, 0.5], np.float32)), {}

    def step(self, action):
        self.t += 1
        obs = (np.array([0.3], np.float32), np.array([0.4, 0.5], np.float32))
        return obs, 1.0, float(abs(action[0]) > 0.5), False, self.t >= 5, {}


def make(name, **kwargs):
    """This module's own `make`, as Safety-Gymnasium has: `Safety-v0` outside Gymnasium's
    registry, the others through it."""
    if name == "Safety-v0":
        return Safety(**kwargs)
    return gym.make(name, **kwargs)


class Discrete(Walk):
    def __init__(self):
        super().__init__()
        self.action_space = spaces.Discrete(3)


class Unbounded(Walk):
    def __init__(self):
        super().__init__()
        self.action_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)


class Binary(Walk):
    def __init__(self):
        super().__init__()
        self.observation_space = spaces.MultiBinary(4)


gym.register("Walk-v0", entry_point=Walk, max_episode_steps=10)
gym.register("Point-v0", entry_point=Point, max_episode_steps=10)
gym.register("Vector-v0", entry_point=Vector, max_episode_steps=5)
gym.register("Discrete-v0", entry_point=Discrete, max_episode_steps=5)
gym.register("Unbounded-v0", entry_point=Unbounded, max_episode_steps=5)
gym.register("Binary-v0", entry_point=Binary, max_episode_steps=5)
gym.register("Endless-v0", entry_point=Walk)
