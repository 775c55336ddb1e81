"""ObjectNavEnv's per-step overhead over the raw embedded controller (target: under 10%).

Both replay the same actions from the same start poses and noise seeds (so the same frames), in
one process, best of two, and read every frame (the controller renders a frame when it is read).
Two regimes: one long episode of moves and turns (no resets), and short episodes that end at a
Stop (p = 1/6 per step, a uniform random policy's rate) so resets are included; the raw side then
teleports to each next episode's start as the env's reset does. The env adds episode bookkeeping,
visit counts, geodesic distance, rewards, the typed records and the info dict.
Run: .venv/bin/python bench/env_speed.py [--steps 3000] [--size 64] [--reward explore-till-seen-count]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from objnav_data.env import make_env
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory


def bench_env(size: int, reward: str):
    return make_env(split="val", procedural_scenes=2, episodes_per_scene=12, width=size, height=size,
                    reward=reward, max_steps=100_000)


def loops(env, steps: int, stop_p: float, rng: np.random.Generator) -> tuple:
    """(run_env, run_raw): the same actions from the same starts and noise seeds through the env
    and through its raw controller (every frame read), each from cold frame caches (a run would
    otherwise find every pose of the run before it cached); each returns its seconds."""
    controller = env.controller
    actions = [5 if rng.random() < stop_p else int(rng.integers(0, 5)) for _ in range(steps)]
    episodes = [int(k) for k in rng.integers(0, len(env.episodes), steps + 1)]  # a start each, at most

    def run_env() -> float:
        k = 0
        controller.clear_frame_cache()  # both sides draw the same poses from cold caches: the same draws
        t0 = time.perf_counter()
        env.reset(options={"episode_index": episodes[0], "noise_seed": 0})
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                k += 1
                env.reset(options={"episode_index": episodes[k], "noise_seed": k})
        return time.perf_counter() - t0

    def start(k: int) -> None:  # what the env's reset asks of the controller
        ep = env.episodes.episodes[episodes[k]]
        if controller.last_event.metadata["sceneName"] != ep.scene:
            controller.reset(ep.scene)
        controller.set_noise_seed(k)
        x, y, z = ep.initial_position
        controller.step(action="TeleportFull", position={"x": x, "y": y, "z": z},
                        rotation={"x": 0.0, "y": ep.initial_orientation, "z": 0.0},
                        horizon=ep.initial_horizon, standing=True).frame

    names = env.action_names

    def run_raw() -> float:
        k = 0
        controller.clear_frame_cache()
        t0 = time.perf_counter()
        start(0)
        for a in actions:
            if a == 5:  # Stop moves nothing; the episode ends and the next one starts
                k += 1
                start(k)
            else:
                controller.step(action=names[a]).frame
        return time.perf_counter() - t0

    return run_env, run_raw


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=positive_int, default=3000)
    ap.add_argument("--size", type=positive_int, default=64)
    ap.add_argument("--reward", default="explore-till-seen-count")
    args = ap.parse_args()
    print(describe(), flush=True)
    env = bench_env(args.size, args.reward)
    rng = np.random.default_rng(0)
    for regime, stop_p in (("no resets", 0.0), ("resets included", 1 / 6)):
        run_env, run_raw = loops(env, args.steps, stop_p, rng)
        run_env()  # warm-up: compiled kernels, camera tables, distance fields
        raw = min(run_raw() for _ in range(2))
        wrapped = min(run_env() for _ in range(2))
        print(f"{args.steps} steps at {args.size}x{args.size}, reward {args.reward}, {regime}: raw controller "
              f"{args.steps / raw:,.0f} steps/s, env {args.steps / wrapped:,.0f} steps/s, overhead "
              f"{100 * (wrapped / raw - 1):.1f}% (target < 10%), {1e6 * (wrapped - raw) / args.steps:.1f} us a step")


if __name__ == "__main__":
    main()
