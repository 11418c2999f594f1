"""Replays an `lp3 rollout` in dm_control, the reference implementation.

Reads the rollout's JSON lines (argument 1), loads the same dm_control task, sets the physics
to line 0's state the way dm_control's own reset does (`reset_context`: mj_resetData, write
qpos/qvel/act, then `after_reset`), applies each line's action with `env.step`, and prints one
JSON line per step: {"t", "obs" (flattened in the suite's key order), "reward"}.

Usage: python dm_control_replay.py DOMAIN TASK ROLLOUT.jsonl
"""

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402


def main():
    domain, task, path = sys.argv[1], sys.argv[2], sys.argv[3]
    with open(path) as f:
        lines = [json.loads(l) for l in f if l.strip()]
    env = suite.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    physics = env.physics
    first = lines[0]
    with physics.reset_context():
        physics.data.qpos[:] = first["qpos"]
        physics.data.qvel[:] = first["qvel"]
        if physics.model.na:
            physics.data.act[:] = first["act"]
    out = sys.stdout
    obs0 = np.concatenate([np.ravel(v) for v in env.task.get_observation(physics).values()])
    out.write(json.dumps({"t": 0, "obs": obs0.tolist(), "reward": None}) + "\n")
    for line in lines[:-1]:
        ts = env.step(np.asarray(line["action"], dtype=np.float64))
        obs = np.concatenate([np.ravel(v) for v in ts.observation.values()])
        out.write(json.dumps({"t": line["t"] + 1, "obs": obs.tolist(), "reward": float(ts.reward)}) + "\n")


if __name__ == "__main__":
    main()
