"""The env's own step and reset times of Safety-Gymnasium's level-2 point tasks, in a plain loop of
random actions (the cost of a run's episodes before lp3's bridge adds anything)."""

import time

import safety_gymnasium as sg

for name in ["SafetyPointGoal2-v0", "SafetyPointButton2-v0", "SafetyPointPush2-v0"]:
    env = sg.make(name)
    env.reset(seed=0)
    env.action_space.seed(0)
    n, cost, t = 1000, 0.0, time.perf_counter()
    for i in range(n):
        o, r, c, te, tr, info = env.step(env.action_space.sample())
        cost += c
    step = (time.perf_counter() - t) / n * 1e6
    resets = []
    for s in (1, 2, 3):
        t = time.perf_counter()
        env.reset(seed=s)
        resets.append((time.perf_counter() - t) * 1e3)
    print(
        f"{name}: {step:.0f} us per step (1000 random steps), reset {min(resets):.0f}-{max(resets):.0f} ms (3 resets), "
        f"obs {env.observation_space.shape[0]}, cost of the 1000 random steps {cost:.0f}"
    )
