"""dm_control's reset distribution, the reference of lp3-env/tests/reset_distribution.rs.

Reads one JSON object on stdin: {"tasks": [[DOMAIN, TASK], ...], "resets": N}; for each task
loads dm_control's suite task with its own random state (seed 0; quadruped-walk with
Real-World-RL's start, below), resets it N times and prints
{"DOMAIN-TASK": {"qpos": [...], "qvel": [...]}}: every reset's state, one list per reset.
"""

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402
from dm_control.rl import control  # noqa: E402

from dm_control.suite import quadruped  # noqa: E402


class RealWorldMove(quadruped.Move):
    """Real-World-RL's quadruped start (`realworldrl_suite/environments/quadruped.py`,
    `RealWorldMove.initialize_episode`; the suite is not on PyPI): upright at a uniformly random
    heading, then dm_control's `_find_non_contacting_height`, then the base task's reset."""

    def initialize_episode(self, physics):
        azimuth = self.random.uniform(0, 2 * np.pi)
        orientation = np.array((np.cos(azimuth / 2), 0, 0, np.sin(azimuth / 2)))
        quadruped._find_non_contacting_height(physics, orientation)
        super(quadruped.Move, self).initialize_episode(physics)


def load(domain, task):
    """dm_control's task, or for quadruped-walk Real-World-RL's start on dm_control's model."""
    if (domain, task) != ("quadruped", "walk"):
        return suite.load(domain, task, task_kwargs={"random": 0})
    physics = quadruped.Physics.from_xml_string(quadruped.make_model(floor_size=20 * 0.5), quadruped.common.ASSETS)
    move = RealWorldMove(desired_speed=0.5, random=0)
    return control.Environment(physics, move, time_limit=20, control_timestep=0.02)


request = json.load(sys.stdin)
out = {}
for domain, task in request["tasks"]:
    env = load(domain, task)
    qpos, qvel = [], []
    for _ in range(request["resets"]):
        env.reset()
        qpos.append(env.physics.data.qpos.tolist())
        qvel.append(env.physics.data.qvel.tolist())
    out[f"{domain}-{task}"] = {"qpos": qpos, "qvel": qvel}
json.dump(out, sys.stdout)
