"""Does overlapping the simulator with the policy pay on this machine? Rollout collection of the CPU
default (32 in-process envs at 64x64, the `cnn` agent) measured three ways, interleaved:
- sequential: the policy on all 32 envs, then the 32 env steps (what `LiveSampler` does), torch
  on the config's `threads` and on one thread;
- overlapped: two groups of 16 envs, one group's env steps on a thread while the policy runs for
  the other (the render kernels release the GIL), torch on the `threads` of the config;
- overlapped, 1 torch thread: the same, with torch on one thread so the two do not share a core.

Run: .venv/bin/python bench/collect_overlap.py [--steps 256] [--rounds 3]
Prints env steps/s of each (median of the rounds); asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import torch
from torch.distributions import Categorical

from objnav_data.env.rewards import reward_config
from objnav_data.env.vector import make_vector_env
from objnav_train.config import TrainConfig
from objnav_train.models import make_agent
from arg_types import positive_int  # bench/, the script's directory


def act(agent, obs: dict, hidden: torch.Tensor):
    o = {k: torch.as_tensor(np.asarray(v))[None] for k, v in obs.items()}
    logits, _, hidden = agent(o, hidden, torch.zeros(1, hidden.shape[1]))
    return Categorical(logits=logits[0]).sample().numpy(), hidden


def sequential(agent, envs, n: int, steps: int) -> float:
    obs, _ = envs.reset(seed=list(range(n)))
    hidden = agent.initial_hidden(n)
    t0 = time.perf_counter()
    for _ in range(steps):
        actions, hidden = act(agent, obs, hidden)
        obs = envs.step(actions)[0]
    return steps * n / (time.perf_counter() - t0)


def overlapped(agent, groups, n: int, steps: int, pool: ThreadPoolExecutor) -> float:
    a, b = groups
    half = n // 2
    obs_a, obs_b = a.reset(seed=list(range(half)))[0], b.reset(seed=list(range(half, n)))[0]
    h_a, h_b = agent.initial_hidden(half), agent.initial_hidden(half)
    t0 = time.perf_counter()
    act_a, h_a = act(agent, obs_a, h_a)
    stepping = pool.submit(a.step, act_a)
    for t in range(steps):
        act_b, h_b = act(agent, obs_b, h_b)  # while group a steps
        obs_a = stepping.result()[0]
        stepping = pool.submit(b.step, act_b)
        if t < steps - 1:
            act_a, h_a = act(agent, obs_a, h_a)  # while group b steps
        obs_b = stepping.result()[0]
        if t < steps - 1:
            stepping = pool.submit(a.step, act_a)
    return steps * n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=positive_int, default=256, help="vector steps per measurement")
    ap.add_argument("--rounds", type=positive_int, default=3)
    args = ap.parse_args()
    base = TrainConfig()
    env_cfg = replace(base.env, reward=reward_config("explore-till-seen-count"))
    n = base.workers
    torch.set_num_threads(base.threads)
    agent = make_agent(base.model, env_cfg.n_actions, 1)
    whole = make_vector_env(env_cfg, n)
    groups = (make_vector_env(env_cfg, n // 2), make_vector_env(replace(env_cfg, seed=env_cfg.seed + 1000 * (n // 2)),
                                                               n // 2))
    rates: dict[str, list[float]] = {"sequential": [], "sequential, 1 torch thread": [], "overlapped": [],
                                     "overlapped, 1 torch thread": []}
    with torch.inference_mode(), ThreadPoolExecutor(1) as pool:
        sequential(agent, whole, n, 16)  # warm-up: scenes built, kernels compiled
        overlapped(agent, groups, n, 16, pool)
        for _ in range(args.rounds):
            rates["sequential"].append(sequential(agent, whole, n, args.steps))
            rates["overlapped"].append(overlapped(agent, groups, n, args.steps, pool))
            torch.set_num_threads(1)
            rates["sequential, 1 torch thread"].append(sequential(agent, whole, n, args.steps))
            rates["overlapped, 1 torch thread"].append(overlapped(agent, groups, n, args.steps, pool))
            torch.set_num_threads(base.threads)
    print(f"rollout collection, {n} envs at {env_cfg.width}x{env_cfg.height}, {base.model.name} "
          f"({base.model.cnn_encoder} encoder, GRU {base.model.hidden}), untrained policy, "
          f"median of {args.rounds} rounds of {args.steps} vector steps:")
    seq = statistics.median(rates["sequential"])
    for name, values in rates.items():
        rate = statistics.median(values)
        print(f"  {name:<28} {rate:7,.0f} env steps/s  ({rate / seq:.2f}x)")


if __name__ == "__main__":
    main()
