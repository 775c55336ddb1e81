"""What the renderer's frame cache (`render.FRAME_CACHE_BYTES` per scene) saves the in-process
vector env: env steps/s with the cache and without it (a budget of 0: only the last frame kept,
as the controller kept it before), the share of frames handed out from the cache, and the bytes
it holds. 32 envs on 8 procedural scenes at 64x64 (the CPU default's env), two policies: uniform
random (episodes of ~6 steps) and Stop with probability 1/2 (~2 steps: a training run's regime
once its agent stops early, as the CPU default's 1M-step run does). Sides alternated over
`--rounds` rounds of `--steps` env steps after a warm-up, medians. Prints, never asserts.

Run: .venv/bin/python bench/frame_cache.py [--rounds 5] [--steps 8192] [--size 64]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from objnav_data.env import EnvConfig
from objnav_data.env.rewards import reward_config
from objnav_data.env.vector import make_vector_env
from objnav_data.sim.render import FRAME_CACHE_BYTES
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory

STOP = 5  # the last of the six actions


def renderers(venv) -> list:
    """The renderers of every scene the envs have loaded (one per scene, shared by the envs)."""
    found = {id(s.renderer): s.renderer for env in venv.envs for s in env.controller._scenes.values()}
    return list(found.values())


def run(venv, n: int, steps: int, p_stop: float, rng: np.random.Generator) -> float:
    t0 = time.perf_counter()
    for _ in range(steps // n):
        venv.step(np.where(rng.random(n) < p_stop, STOP, rng.integers(0, STOP, n)))
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=positive_int, default=5)
    ap.add_argument("--steps", type=positive_int, default=8192)
    ap.add_argument("--envs", type=positive_int, default=32)
    ap.add_argument("--size", type=positive_int, default=64)
    args = ap.parse_args()
    print(describe(), flush=True)
    n = args.envs
    cfg = EnvConfig(width=args.size, height=args.size, procedural_scenes=8, episodes_per_scene=24,
                    reward=reward_config("explore-till-seen-count"))
    sides = {"cache": make_vector_env(cfg, n), "none": make_vector_env(cfg, n)}  # the same seeds: the same episodes
    for side, venv in sides.items():
        venv.reset(seed=list(range(n)))
    print(f"{n} envs, 8 procedural scenes, {args.size}x{args.size} RGB; cache {FRAME_CACHE_BYTES >> 20} MB a scene; "
          f"{args.rounds} rounds of {args.steps:,} env steps, sides alternated on the same actions", flush=True)
    for k, (label, p_stop) in enumerate((("uniform random", 1 / 6), ("Stop with p 1/2", 0.5))):
        for side, venv in sides.items():  # warm-up: every scene loaded, kernels compiled, the cache filled
            run(venv, n, 4 * args.steps, p_stop, np.random.default_rng(k))
            for r in renderers(venv):
                r.cache_bytes = FRAME_CACHE_BYTES if side == "cache" else 0
        rates: dict[str, list[float]] = {"cache": [], "none": []}
        before = [(r.hits, r.draws) for r in renderers(sides["cache"])]
        for i in range(args.rounds):
            for side, venv in sides.items():
                rates[side].append(run(venv, n, args.steps, p_stop, np.random.default_rng([k, i])))
        after = [(r.hits, r.draws) for r in renderers(sides["cache"])]
        hits = sum(a[0] - b[0] for a, b in zip(after, before))
        draws = sum(a[1] - b[1] for a, b in zip(after, before))
        held = sum(r.cached_bytes for r in renderers(sides["cache"]))
        with_cache, without = statistics.median(rates["cache"]), statistics.median(rates["none"])
        print(f"{label:<16} with the cache {with_cache:,.0f} env steps/s, without {without:,.0f} "
              f"({with_cache / without:.2f}x); {hits / (hits + draws):.0%} of frames from the cache, "
              f"{held / 2**20:.1f} MB held; rounds: "
              f"{', '.join(f'{a:,.0f}/{b:,.0f}' for a, b in zip(rates['cache'], rates['none']))}", flush=True)


if __name__ == "__main__":
    main()
