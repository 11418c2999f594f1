"""dm_control's reset distribution, the reference of lp3-env/tests/reset_distribution.rs.

Reads one JSON object on stdin: {"tasks": [[DOMAIN, TASK], ...], "resets": N}; for each task
loads dm_control's suite task with its own random state (seed 0), resets it N times and prints
{"DOMAIN-TASK": {"qpos": [...], "qvel": [...]}}: every reset's state, one list per reset.
"""

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")

from dm_control import suite  # noqa: E402

request = json.load(sys.stdin)
out = {}
for domain, task in request["tasks"]:
    env = suite.load(domain, task, task_kwargs={"random": 0})
    qpos, qvel = [], []
    for _ in range(request["resets"]):
        env.reset()
        qpos.append(env.physics.data.qpos.tolist())
        qvel.append(env.physics.data.qvel.tolist())
    out[f"{domain}-{task}"] = {"qpos": qpos, "qvel": qvel}
json.dump(out, sys.stdout)
