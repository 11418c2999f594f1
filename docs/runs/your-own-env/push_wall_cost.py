"""Meta-World's `push-wall-v3` with a cost of the user's own: the Sawyer arm pushes a puck past a
wall to a goal, and a step costs 1 when the gripper or the puck touches the wall.

    PYTHONPATH=docs/runs/your-own-env lp3 tasks gym:push_wall_cost:PushWallCost-v0 \
        --python target/deps/metaworld-venv/bin/python

The objectives lp3 reads: `task` (Meta-World's reward, 0 to 10 a step), and the info keys
`wall_contact` (0 or 1 a step; name it `-info:wall_contact` to train it as a cost) and `success`
(1 while the puck is within 5 cm of the goal). The contact is read from MuJoCo's contact list
after each step, so it counts the touches the physics resolved, not a distance.
"""

import gymnasium as gym
import metaworld  # noqa: F401  (registers Meta-World/MT1)
import mujoco


class PushWallCost(gym.Wrapper):
    """`Meta-World/MT1` `push-wall-v3` (a goal and puck position drawn from its 50 tasks at each
    reset) with `info["wall_contact"]`."""

    def __init__(self, seed=None):
        super().__init__(gym.make("Meta-World/MT1", env_name="push-wall-v3", seed=seed))
        model = self.env.unwrapped.model

        def geoms(*bodies):
            ids = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies}
            assert -1 not in ids, f"push-wall-v3 has no body among {bodies}"
            return {g for g in range(model.ngeom) if model.geom_bodyid[g] in ids}

        self._wall = geoms("wall")
        self._movers = geoms("hand", "rightclaw", "rightpad", "leftclaw", "leftpad", "obj")

    def touches_wall(self):
        contact = self.env.unwrapped.data.contact
        for a, b in zip(contact.geom1, contact.geom2):
            if (a in self._wall and b in self._movers) or (b in self._wall and a in self._movers):
                return True
        return False

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, wall_contact=float(self.touches_wall()))
        return obs, reward, terminated, truncated, info


gym.register("PushWallCost-v0", entry_point=PushWallCost, max_episode_steps=500)
