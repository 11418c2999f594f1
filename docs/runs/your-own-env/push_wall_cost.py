"""Meta-World's `push-wall-v3` with a cost of the user's own: the Sawyer arm pushes a puck past a
wall to a goal, and a step costs 1 when the gripper or the puck touches the wall.

    PYTHONPATH=docs/runs/your-own-env lp3 tasks gym:push_wall_cost:PushWallCost-v0 \
        --python target/deps/metaworld-venv/bin/python

The objectives lp3 reads: `task` (Meta-World's reward, 0 to 10 a step), and the info keys
`wall_contact` (0 or 1 a step; name it `-info:wall_contact` to train it as a cost) and `success`
(1 while the puck is within 5 cm of the goal). The touch is read from MuJoCo's contact list as
the step's last physics substep leaves it (of 5), where MuJoCo counts a pair within its geoms'
margin (1 mm for the pads and claws) as in contact.
"""

import gymnasium as gym
import metaworld  # noqa: F401  (registers Meta-World/MT1)
import mujoco
import numpy as np


class PushWallCost(gym.Wrapper):
    """`Meta-World/MT1` `push-wall-v3`, its 50 goal and puck positions drawn once from `tasks_seed`
    (the same in every worker), one of them drawn at each reset, with `info["wall_contact"]`."""

    def __init__(self, tasks_seed=0):
        super().__init__(gym.make("Meta-World/MT1", env_name="push-wall-v3", seed=tasks_seed))
        model = self.env.unwrapped.model

        def geoms(*bodies):
            ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
            assert -1 not in ids, f"push-wall-v3 has no body among {bodies}"
            return np.flatnonzero(np.isin(model.geom_bodyid, ids))

        self._wall = geoms("wall")
        self._movers = geoms("hand", "rightclaw", "rightpad", "leftclaw", "leftpad", "obj")

    def reset(self, *, seed=None, options=None):
        # Meta-World's own reset ignores `seed`; its generator (which also draws the task) is
        # seeded this way, so that lp3's `reset(seed=…)` gives the same episode every time.
        if seed is not None:
            self.env.unwrapped.seed(seed)
        return self.env.reset(options=options)

    def touches_wall(self):
        pairs = self.env.unwrapped.data.contact.geom  # (contacts, 2)
        a_wall, b_wall = np.isin(pairs[:, 0], self._wall), np.isin(pairs[:, 1], self._wall)
        a_mover, b_mover = np.isin(pairs[:, 0], self._movers), np.isin(pairs[:, 1], self._movers)
        return bool(np.any((a_wall & b_mover) | (b_wall & a_mover)))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, wall_contact=float(self.touches_wall()))
        return obs, reward, terminated, truncated, info


gym.register("PushWallCost-v0", entry_point=PushWallCost, max_episode_steps=500)
