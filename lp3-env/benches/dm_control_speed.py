"""dm_control's control steps per second on one task (the peer of `cargo xtask bench env`).

Usage: python dm_control_speed.py DOMAIN TASK EPISODES
Prints {"steps": N, "seconds": S}: N control steps with uniform random actions, timed around
`env.step` only (resets excluded), single thread.
"""

import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402


def main():
    domain, task, episodes = sys.argv[1], sys.argv[2], int(sys.argv[3])
    env = suite.load(domain, task, task_kwargs={"random": 0})
    spec = env.action_spec()
    rng = np.random.RandomState(0)
    steps, seconds = 0, 0.0
    for _ in range(episodes):
        ts = env.reset()
        actions = rng.uniform(spec.minimum, spec.maximum, size=(1000,) + spec.shape)
        i = 0
        start = time.perf_counter()
        while not ts.last():
            ts = env.step(actions[i])
            i += 1
        seconds += time.perf_counter() - start
        steps += i
    print(json.dumps({"steps": steps, "seconds": seconds}))


if __name__ == "__main__":
    main()
