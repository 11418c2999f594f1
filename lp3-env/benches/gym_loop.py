"""The bridge benchmark's peer: `envs` Gymnasium environments stepped in a plain Python loop
with uniform random actions drawn for the whole batch at once (as the bridge's come, a batch per
message); an ended episode is reset inside the loop, as a training loop must. Prints JSON:
steps, wall seconds, CPU seconds."""

import json
import sys
import time

import gymnasium as gym
import numpy as np

env_id, envs, batches = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
make_kwargs = {"disable_env_checker": True}
pool = [gym.make(env_id, **make_kwargs) for _ in range(envs)]
for i, env in enumerate(pool):
    env.reset(seed=i)
space = pool[0].action_space
rng = np.random.default_rng(1)
started, cpu = time.perf_counter(), time.process_time()
for _ in range(batches):
    actions = rng.uniform(space.low, space.high, size=(envs, space.shape[0])).astype(space.dtype)
    for env, action in zip(pool, actions):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
seconds, cpu = time.perf_counter() - started, time.process_time() - cpu
print(json.dumps({"steps": envs * batches, "seconds": seconds, "cpu_seconds": cpu}))
