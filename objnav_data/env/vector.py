"""Many ObjectNav envs as one gymnasium vector env.

- `in_process` (the embedded simulator's default): `BatchedVectorEnv`, N envs of this process
  stepped by one call, sharing one episode set and one scene cache (each scene built, and its
  goal and distance fields computed, once for all N); observations are written into one
  preallocated (N, H, W, 3) array, reused by the next step (copy what you keep).
- `processes`: gymnasium's `AsyncVectorEnv`, one process per env, each with its own episode set
  (seeded per worker) and scenes: for AI2-THOR, whose Unity process per env needs it.
- on the Ray backend, `ray_vector.RayVectorEnv`: one Ray actor per env across a cluster's nodes,
  each env made as `in_process` makes it (same seeds and episode set: the same steps).

Both use autoreset mode SAME_STEP: an env that ends is reset within the same `step`, the new
episode's first observation is returned, the ending one's is in `infos["final_obs"]` and its
info in `infos["final_info"]` (with gymnasium's `_key` masks). Env k is seeded
`config.seed + 1000 k`, as the process workers are. `BatchedVectorEnv` batches infos itself
instead of being gymnasium's `SyncVectorEnv` over the same envs: `bench/vector_speed.py`, six
interleaved rounds of 8,192 random-policy steps with 32 envs at 64x64, median 5,046 against 4,437
env steps/s, faster in 5 rounds of 6 and level in one.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import chain, repeat

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from objnav_data.env.config import EnvConfig
from objnav_data.errors import ObjnavError
from objnav_data.env.objectnav_env import EnvFactory, ObjectNavEnv, episode_set_for, make_env

MODES = ("in_process", "processes")
_NUMBERS = (bool, int, float)


def batch_infos(infos: list[dict | None]) -> dict:
    """Per-env info dicts (None: no info for that env) as gymnasium's vector info: per key an
    array over envs (numbers as numbers, anything else as objects) and a `_key` mask. A key every
    env has (most of them, every step) takes one pass over the envs; the type checks run in C.
    Only the envs with an info are looked at: the final infos of a step are a few of N."""
    n = len(infos)
    rows = [i for i, info in enumerate(infos) if info]
    present = infos if len(rows) == n else [infos[i] for i in rows]
    everyone = np.ones(n, bool)  # each key's mask its own copy (np.ones costs 3x a copy)
    out: dict = {}
    for key in dict.fromkeys(chain.from_iterable(present)):  # every key, in first-seen order
        try:
            values, at = [info[key] for info in present], rows
        except KeyError:  # missing from some envs' infos
            at = [i for i in rows if key in infos[i]]
            values = [infos[i][key] for i in at]
        whole = len(at) == n
        mask = everyone.copy() if whole else _scatter(np.zeros(n, bool), at, repeat(True))
        if all(map(isinstance, values, repeat(dict))):
            if not whole:
                values = _scatter([None] * n, at, values)
            out[key] = batch_infos(values)
        elif len(kinds := set(map(type, values))) == 1 and (kind := kinds.pop()) in _NUMBERS:
            out[key] = np.fromiter(values, dtype=kind, count=n) if whole else _scatter(np.zeros(n, kind), at, values)
        else:  # objects as they are (a tuple stays one element); None where an env has none
            out[key] = np.fromiter(values, dtype=object, count=n) if whole \
                else _scatter(np.empty(n, dtype=object), at, values)
        out[f"_{key}"] = mask
    return out


def _scatter(out, at: list[int], values):
    """`out` with `values` at positions `at`, one by one: for the few envs of a step's final infos
    this is 2x faster than numpy's fancy indexing, which converts the positions to an array first."""
    for i, v in zip(at, values):
        out[i] = v
    return out


class BatchedVectorEnv(gym.vector.VectorEnv):
    """N ObjectNav envs of this process behind one `step(actions)` (autoreset SAME_STEP)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, envs: list[ObjectNavEnv]) -> None:
        self.envs = envs
        self._allocate(len(envs), envs[0].observation_space, envs[0].action_space)

    def _allocate(self, n: int, observation_space, action_space) -> None:
        """Spaces and the batch buffers (observations reused step to step)."""
        self.num_envs = n
        self.single_observation_space = observation_space
        self.single_action_space = action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._obs = {k: np.zeros((self.num_envs,) + s.shape, s.dtype)
                     for k, s in self.single_observation_space.spaces.items()}

    def _put(self, results: list[tuple]) -> None:
        """Each env's observation (the first item of its result) into the batch, key by key."""
        for k, batch in self._obs.items():
            for i, res in enumerate(results):
                batch[i] = res[0][k]

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        seeds = seed if isinstance(seed, (list, tuple)) else [None if seed is None else seed + i
                                                              for i in range(self.num_envs)]
        results = self._reset_all(seeds, options)
        self._put(results)
        return self._obs, batch_infos([info for _, info in results])

    def _reset_all(self, seeds: list, options: dict | None) -> list[tuple[dict, dict]]:
        return [env.reset(seed=s, options=options) for env, s in zip(self.envs, seeds)]

    def _step_all(self, actions) -> list[tuple]:
        return [autoreset_step(env, a) for env, a in zip(self.envs, actions.tolist())]

    def step(self, actions):
        actions = np.asarray(actions)  # checked whole first: a bad one must not leave some envs stepped
        n_actions = self.single_action_space.n
        if actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer) \
                or (self.num_envs and not 0 <= actions.min() <= actions.max() < n_actions):
            raise ObjnavError(f"actions {actions.tolist()!r}: need one integer from 0 to {n_actions - 1} for each "
                              f"of the {self.num_envs} envs (shape ({self.num_envs},))")
        results = self._step_all(actions)
        n = self.num_envs
        self._put(results)
        rewards = np.fromiter([res[1] for res in results], dtype=np.float64, count=n)
        terminated = np.fromiter([res[2] for res in results], dtype=bool, count=n)
        truncated = np.fromiter([res[3] for res in results], dtype=bool, count=n)
        out = batch_infos([res[4] for res in results])
        ended = terminated | truncated  # where autoreset_step gave the ended episode's (obs, info)
        if ended.any():
            final_obs = np.empty(n, dtype=object)
            finals: list = [None] * n
            for i in np.flatnonzero(ended).tolist():
                final_obs[i], finals[i] = results[i][5]
            out["final_obs"], out["_final_obs"] = final_obs, ended
            out["final_info"], out["_final_info"] = batch_infos(finals), ended
        return self._obs, rewards, terminated, truncated, out

    # exact save and restore: the attribute interface AsyncVectorEnv offers
    def get_attr(self, name: str) -> tuple:
        return tuple(getattr(env, name) for env in self.envs)

    def set_attr(self, name: str, values) -> None:
        for env, value in zip(self.envs, values):
            setattr(env, name, value)

    def close_extras(self, **kwargs) -> None:
        for env in self.envs:
            env.close()


def autoreset_step(env: ObjectNavEnv, action) -> tuple:
    """(obs, reward, terminated, truncated, info, final): one step, and where the episode ended,
    the next one's reset (obs and info are then its) with `final` = (the last obs, its info)."""
    obs, r, term, trunc, info = env.step(action)
    if not (term or trunc):
        return obs, r, term, trunc, info, None
    final = (obs, info)  # the env's observations are its caller's own
    obs, info = env.reset()
    return obs, r, term, trunc, info, final


def worker_env(config: EnvConfig, k: int, episodes=None, scene_cache: dict | None = None) -> ObjectNavEnv:
    """Env k of a vector env: seeded `config.seed + 1000 k`, on the shared episode set."""
    return make_env(replace(config, seed=config.seed + 1000 * k), episodes=episodes if episodes is not None else episode_set_for(config),
                    scene_cache=scene_cache)


def make_vector_env(config: EnvConfig, n: int, mode: str = "in_process") -> gym.vector.VectorEnv:
    """`n` envs of `config` as one vector env, in this process or one process each (Ray actors:
    `ray_vector.RayVectorEnv`)."""
    if mode == "processes":
        return gym.vector.AsyncVectorEnv([EnvFactory(config, worker=k) for k in range(n)],
                                         autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    if mode != "in_process":
        raise ValueError(f"vector mode must be one of {MODES}, got {mode!r}")
    episodes = episode_set_for(config)
    scenes: dict = {}
    return BatchedVectorEnv([worker_env(config, k, episodes, scenes) for k in range(n)])
