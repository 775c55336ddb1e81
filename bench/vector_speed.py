"""The in-process vector env against gymnasium's own `SyncVectorEnv` on the same envs (shared
episode set and scene cache, SAME_STEP autoreset, no copies), rounds interleaved: the measurement
behind writing `BatchedVectorEnv` (its own info batching) instead of using the library's.

Run: .venv/bin/python bench/vector_speed.py [--envs 32] [--steps 4096] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import gymnasium as gym
import numpy as np

from objnav_data.env import EnvConfig, episode_set_for, make_env
from objnav_data.env.rewards import reward_config
from objnav_data.env.vector import make_vector_env
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory


def sync_vector_env(config: EnvConfig, n: int) -> gym.vector.SyncVectorEnv:
    episodes, scenes = episode_set_for(config), {}
    fns = [lambda k=k: make_env(replace(config, seed=config.seed + 1000 * k), episodes=episodes, scene_cache=scenes)
           for k in range(n)]
    return gym.vector.SyncVectorEnv(fns, copy=False, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def rate(env, n: int, steps: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    for _ in range(steps // n):
        env.step(rng.integers(0, 6, n))  # a uniform random policy: resets about every 6 steps
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--envs", type=positive_int, default=32)
    ap.add_argument("--steps", type=positive_int, default=4096)
    ap.add_argument("--rounds", type=positive_int, default=3)
    args = ap.parse_args()
    print(describe(), flush=True)
    cfg = EnvConfig(width=64, height=64, procedural_scenes=8, reward=reward_config("explore-till-seen-count"))
    envs = {"BatchedVectorEnv": make_vector_env(cfg, args.envs), "gymnasium SyncVectorEnv": sync_vector_env(cfg, args.envs)}
    for env in envs.values():
        env.reset(seed=list(range(args.envs)))
        rate(env, args.envs, args.steps, 99)  # warm-up: scenes, goal fields, compiled kernels
    results = {name: [] for name in envs}
    for r in range(args.rounds):
        for name, env in envs.items():
            results[name].append(rate(env, args.envs, args.steps, r))
    for name, rates in results.items():
        print(f"{name:<24} {args.envs} envs at 64x64: {np.median(rates):,.0f} env steps/s "
              f"(rounds: {', '.join(f'{x:,.0f}' for x in rates)})")


if __name__ == "__main__":
    main()
