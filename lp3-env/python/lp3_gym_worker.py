"""lp3's Gymnasium worker: steps a few environments of one task for an lp3 process.

Started by lp3-env (`gym` module) as `python -u -c <this file> <settings JSON>`. It speaks a
binary protocol on the file descriptor that was its stdout; the user's prints go to stderr.

lp3 -> worker, one message at a time:
  b"S" + float32[n * action_dim]      step every environment with its action
  b"R" + uint32 index + uint64 seed   reset environment `index` with `reset(seed=seed)`
  b"C"                                report the time spent inside `env.step`
  b"Q"                                quit
worker -> lp3, frames of b"<tag>" + uint32 length + payload:
  H  JSON: the task's spec (sent once, after the probe)
  O  float32[obs_dim]                 the observation after a reset
  T  float32[n*obs_dim] float32[n*k] uint8[n*2] (terminated, truncated) after a step
  C  float64 seconds uint64 steps     wall-clock seconds inside `env.step` and the steps they
                                      took, since the worker began serving (the probe's steps
                                      are not counted): the bridge benchmark's measure of the
                                      env's own step time
  E  JSON: {"env", "kind", "message", "traceback"}: the step or reset failed; the worker exits

The environments are stepped in a loop here rather than through `gymnasium.vector`: its vector
envs assume the five-value `step` and a scalar reward, and Safety-Gymnasium's six values and
MO-Gymnasium's vector rewards are two of the conventions lp3 reads. The loop is what
`SyncVectorEnv` does, without autoreset: lp3 resets an environment itself, with its own seed.
"""

import json
import math
import os
import signal
import struct
import sys
import time
import traceback

# lp3 ends its workers (the quit message, the pipe's end, or a kill): a terminal's Ctrl-C, a
# `timeout` or a service manager's stop of the whole group is lp3's to act on (it writes its
# checkpoint first), and a write to the terminal from this background process group goes
# through even under `stty tostop`.
for _signal in (signal.SIGINT, signal.SIGTERM, signal.SIGTTOU):
    signal.signal(_signal, signal.SIG_IGN)


class Refusal(Exception):
    """The task cannot be trained by lp3 (a space, a missing time limit, an objective)."""


def make_env(env_id, kwargs):
    import gymnasium

    module, _, name = env_id.rpartition(":")
    if module:
        mod = __import__(module, fromlist=["make"])
        # A module with its own `make` (Safety-Gymnasium, MO-Gymnasium) builds its envs with
        # their own wrappers (Safety-Gymnasium's time limit passes six values on); other
        # modules register theirs with Gymnasium's registry when imported.
        if callable(getattr(mod, "make", None)):
            return mod.make(name, **kwargs)
    # Gymnasium's passive checker refuses Safety-Gymnasium's six-value step and warns on
    # vector rewards: off unless the user asks for it.
    kwargs = {"disable_env_checker": True, **kwargs}
    return gymnasium.make(env_id, **kwargs)


def describe(space):
    return repr(space)


def check_obs_space(space, path="observation_space"):
    from gymnasium import spaces

    if isinstance(space, spaces.Box):
        return
    if isinstance(space, spaces.Dict):
        for key, sub in space.spaces.items():
            check_obs_space(sub, f"{path}[{key!r}]")
        return
    if isinstance(space, spaces.Tuple):
        for i, sub in enumerate(space.spaces):
            check_obs_space(sub, f"{path}[{i}]")
        return
    raise Refusal(f"{path} is {describe(space)}: lp3 takes Box, or Dict/Tuple of Box")


def flattener(space):
    """The observation as float32 values: a Box's in C order; a Dict's or Tuple's by
    `gymnasium.spaces.flatten` (a Dict by its sorted keys, a Tuple in order)."""
    from gymnasium import spaces
    import numpy as np

    if isinstance(space, spaces.Box):
        return lambda obs: np.asarray(obs, dtype=np.float32).reshape(-1)
    return lambda obs: np.asarray(spaces.flatten(space, obs), dtype=np.float32).reshape(-1)


class Objectives:
    """How one step's returned values become lp3's objectives (higher is better)."""

    def __init__(self, convention, native, extra):
        self.convention = convention  # "scalar", "vector" or "safety"
        self.native = native  # names of the env's own objectives
        self.extra = extra  # [(name, info key, sign)]

    @property
    def names(self):
        return self.native + [e[0] for e in self.extra]

    def values(self, result):
        if self.convention == "safety":
            obs, reward, cost, terminated, truncated, info = result
            values = [float(reward), -float(cost)]
        elif self.convention == "scalar":
            obs, reward, terminated, truncated, info = result
            values = [float(reward)]
        else:
            import numpy as np

            obs, reward, terminated, truncated, info = result
            r = np.asarray(reward, dtype=np.float64).reshape(-1)
            if r.size != len(self.native):
                raise ValueError(f"reward has {r.size} values, the task's first step had {len(self.native)}")
            values = r.tolist()
        for name, key, sign in self.extra:
            if key not in info:
                raise KeyError(f"objective {name}: info has no key {key!r} (keys {sorted(info)})")
            values.append(sign * float(info[key]))
        return obs, values, bool(terminated), bool(truncated)


def reward_names(env, count):
    for holder in (env, env.unwrapped):
        for attr in ("reward_names", "objective_names"):
            names = getattr(holder, attr, None) or getattr(holder, "metadata", {}).get(attr)
            if names is not None and len(names) == count:
                return [str(n) for n in names]
    return [f"r{i}" for i in range(count)]


def read_objectives(env, result, wanted):
    """The convention from a probe step's result, and the `info:` objectives asked for."""
    import numpy as np

    if len(result) == 6:
        convention, native = "safety", ["task", "cost"]
    elif len(result) == 5:
        r = np.asarray(result[1]).reshape(-1)
        if r.size == 1 and np.ndim(result[1]) == 0:
            convention, native = "scalar", ["task"]
        else:
            convention, native = "vector", reward_names(env, r.size)
    else:
        raise Refusal(f"step returned {len(result)} values: lp3 reads 5 (Gymnasium) or 6 (Safety-Gymnasium)")
    info = result[-1]
    numeric = sorted(k for k, v in info.items() if np.ndim(v) == 0 and isinstance(v, (int, float, np.number)))
    extra = []
    for name in wanted or []:
        sign, key = (-1.0, name[len("-info:"):]) if name.startswith("-info:") else (1.0, name[len("info:"):])
        if not (name.startswith("info:") or name.startswith("-info:")):
            continue
        if key not in numeric:
            raise Refusal(f"objective {name}: the first step's info has no numeric key {key!r}; it has {numeric}")
        extra.append((name, key, sign))
    return Objectives(convention, native, extra), numeric


def probe_bounds(env, objectives, obs_space, steps, seed):
    """Per-step reward bounds measured over `steps` random-action steps, widened by half the
    range on each side (the critic's support must hold every return it will see); a value that
    stayed constant is widened by one unit (or its own size) either side."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    k = len(objectives.names)
    lo, hi = [math.inf] * k, [-math.inf] * k
    for _ in range(steps):
        _, values, terminated, truncated = objectives.values(env.step(env.action_space.sample()))
        lo = [min(a, v) for a, v in zip(lo, values)]
        hi = [max(a, v) for a, v in zip(hi, values)]
        if terminated or truncated:
            env.reset()
    bounds = []
    for a, b in zip(lo, hi):
        if b - a < 1e-6:
            # Constant over the probe (a sparse cost never met, say): its scale is unknown, so
            # it is taken as at least one unit either side.
            pad = max(1.0, abs(a))
        else:
            pad = max(0.5 * (b - a), 0.1 * max(abs(a), abs(b)))
        bounds.append([a - pad, b + pad])
    return bounds


def hello(settings):
    from gymnasium import spaces
    import numpy as np

    env = make_env(settings["id"], settings["kwargs"])
    check_obs_space(env.observation_space)
    act = env.action_space
    if not isinstance(act, spaces.Box) or len(act.shape) != 1:
        raise Refusal(f"action_space is {describe(act)}: lp3 takes a one-dimensional Box")
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise Refusal(f"action_space {describe(act)} has infinite bounds: wrap the env in gymnasium.wrappers.ClipAction or RescaleAction")
    limit = env.spec.max_episode_steps if env.spec is not None else None
    if not limit:
        raise Refusal("the env has no time limit (spec.max_episode_steps): register it with one, or pass max_episode_steps=N")
    env.reset(seed=settings["seed"])
    probe = env.step(((act.low + act.high) / 2).astype(act.dtype))
    objectives, numeric = read_objectives(env, probe, settings.get("objectives"))
    given = settings.get("reward_bounds") or {}
    unknown = sorted(set(given) - set(objectives.names))
    if unknown:
        raise Refusal(f"reward_bounds names {unknown}, the task's objectives are {objectives.names}")
    measured = probe_bounds(env, objectives, env.observation_space, settings["probe_steps"], settings["seed"])
    bounds = [list(map(float, given[n])) if n in given else b for n, b in zip(objectives.names, measured)]
    dt = control_timestep(env.unwrapped)
    spec = {
        "obs_dim": int(spaces.flatdim(env.observation_space)),
        "action_dim": int(act.shape[0]),
        "action_low": [float(x) for x in act.low],
        "action_high": [float(x) for x in act.high],
        "objectives": objectives.names,
        "convention": objectives.convention,
        "info_keys": numeric,
        "reward_bounds": bounds,
        "bounds_given": [n in given for n in objectives.names],
        "episode_len": int(limit),
        "control_timestep": dt,
        "observation_space": describe(env.observation_space),
        "action_space": describe(act),
    }
    return env, objectives, spec


def control_timestep(env):
    """Seconds of simulated time per step: Gymnasium's `dt` (its MuJoCo envs have it), else
    Safety-Gymnasium's physics step times its frame skip (the mean one, n·p, when the skip is
    drawn), else 0 (not known: lp3 treats the task as non-physical)."""
    try:
        dt = float(getattr(env, "dt", None))  # NumPy scalars too
    except (TypeError, ValueError):
        dt = 0.0
    if math.isfinite(dt) and dt > 0:
        return dt
    task = getattr(env, "task", None)
    try:
        sim = task.sim_conf
        dt = float(task.model.opt.timestep) * sim.frameskip_binom_n * sim.frameskip_binom_p
    except (AttributeError, TypeError, ValueError):
        return 0.0
    return dt if math.isfinite(dt) and dt > 0 else 0.0


class Channel:
    def __init__(self):
        self.out = os.fdopen(os.dup(1), "wb", buffering=0)
        os.dup2(2, 1)  # the user's prints go to stderr, not into the protocol
        sys.stdout = sys.stderr
        self.inp = os.fdopen(os.dup(0), "rb", buffering=0)

    def send(self, tag, payload):
        self.out.write(tag + struct.pack("<I", len(payload)) + payload)

    def error(self, env, kind, exc):
        body = {
            "env": env,
            "kind": kind,
            "message": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
        }
        self.send(b"E", json.dumps(body).encode())

    def read(self, n):
        data = b""
        while len(data) < n:
            chunk = self.inp.read(n - len(data))
            if not chunk:
                raise EOFError
            data += chunk
        return data


def check_finite(values, what):
    import numpy as np

    if not np.all(np.isfinite(values)):
        raise FloatingPointError(f"{what} is not finite: {values}")


def serve(channel, envs, objectives, spec):
    from gymnasium import spaces
    import numpy as np

    n, a, d = len(envs), spec["action_dim"], spec["obs_dim"]
    flat = flattener(envs[0].observation_space)
    # An observation of a one-dimensional Box's own shape is taken as it is (converted with the
    # batch); any other is flattened on its own and its size checked.
    space = envs[0].observation_space
    shape = space.shape if isinstance(space, spaces.Box) and len(space.shape) == 1 else object()
    dtype = envs[0].action_space.dtype
    clock, env_seconds, env_steps = time.perf_counter, 0.0, 0
    while True:
        op = channel.read(1)
        if op == b"Q":
            return
        if op == b"C":
            channel.send(b"C", struct.pack("<dQ", env_seconds, env_steps))
            continue
        if op == b"R":
            index, seed = struct.unpack("<IQ", channel.read(12))
            try:
                obs = flat(envs[index].reset(seed=int(seed))[0])
                if obs.size != d:
                    raise ValueError(f"reset's observation has {obs.size} values, the space has {d}")
                check_finite(obs, "reset's observation")
            except Exception as exc:  # reported to lp3 with its traceback
                channel.error(index, kind(exc), exc)
                return
            channel.send(b"O", obs.tobytes())
            continue
        actions = np.frombuffer(channel.read(4 * n * a), dtype=np.float32).reshape(n, a).astype(dtype, copy=False)
        # Each env's values are gathered as they come and converted once per batch: a numpy
        # row assignment per env costs more than the conversion of the whole batch. Each env is
        # stepped once before the conversion, so an env that returns its own buffer each step is
        # read before it is written again.
        obs_rows, value_rows, flags = [], [], []
        for i, env in enumerate(envs):
            try:
                started = clock()
                result = env.step(actions[i])
                env_seconds += clock() - started
                obs, values, terminated, truncated = objectives.values(result)
                if getattr(obs, "shape", None) != shape:
                    obs = flat(obs)
                    if obs.size != d:
                        raise ValueError(f"step's observation has {obs.size} values, the space has {d}")
            except Exception as exc:  # reported to lp3 with its traceback
                channel.error(i, kind(exc), exc)
                return
            obs_rows.append(obs)
            value_rows.append(values)
            flags += (terminated, truncated)
        env_steps += n
        try:
            obs_out = np.asarray(obs_rows, dtype=np.float32).reshape(n, d)
            rew_out = np.asarray(value_rows, dtype=np.float32)
        except (TypeError, ValueError):  # an observation of the right shape, not of numbers
            for i, obs in enumerate(obs_rows):
                try:
                    np.asarray(obs, dtype=np.float32)
                except (TypeError, ValueError) as exc:
                    channel.error(i, "raised", ValueError(f"step's observation is not numbers ({exc})"))
                    return
            raise
        # Finite values checked over the whole batch at once; the first bad env is named.
        if np.isfinite(obs_out).all() and np.isfinite(rew_out).all():
            channel.send(b"T", b"".join((obs_out.data, rew_out.data, bytes(flags))))
            continue
        for what, values in (("step's observation", obs_out), ("step's objectives", rew_out)):
            bad = ~np.isfinite(values).all(axis=1)
            if bad.any():
                i = int(np.argmax(bad))
                try:
                    check_finite(values[i], what)
                except FloatingPointError as exc:
                    channel.error(i, kind(exc), exc)
                    return


def kind(exc):
    if isinstance(exc, FloatingPointError):
        return "non-finite"
    if isinstance(exc, ValueError) and "values, the" in str(exc):
        return "shape"
    return "raised"


def main():
    settings = json.loads(sys.argv[1])
    channel = Channel()
    try:
        env, objectives, spec = hello(settings)
        envs = [env] + [make_env(settings["id"], settings["kwargs"]) for _ in range(settings["envs"] - 1)]
    except Refusal as exc:
        channel.send(b"E", json.dumps({"env": None, "kind": "refused", "message": str(exc), "traceback": ""}).encode())
        return
    except Exception as exc:  # the env could not be built: its own traceback goes to lp3
        channel.error(None, "make", exc)
        return
    channel.send(b"H", json.dumps(spec).encode())
    try:
        serve(channel, envs, objectives, spec)
    except EOFError:
        pass


try:
    main()
except BrokenPipeError:
    pass  # lp3 has gone (killed while this worker built its envs or stepped): none to answer

