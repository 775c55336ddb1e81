"""Does learning on one thread while the next rollout is collected pay on this machine? The CPU
default (32 in-process envs at 64x64, the `cnn` agent, PPO 4 epochs) measured, interleaved:
- sequential: collect a rollout, then learn on it (what `objnav-train` does);
- overlapped (PPO with a policy lag of one update, as asynchronous samplers run it): the learner
  updates on rollout k in a thread while the sampler collects rollout k+1 with a copy of the
  policy before that update; torch in the learner's thread on 2 threads, or on 1 so the two do
  not share a core.
Times are of steady-state updates (the first, alone, is left out). Not built into the trainer:
see the README, "Training throughput on CPUs".

Run: .venv/bin/python bench/learn_overlap.py [--updates 4] [--rounds 4]
Prints env steps/s of each (median of the rounds); asserts nothing.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import threading
import time

import numpy as np
import torch

from objnav_data.env.vector import make_vector_env
from objnav_train.config import TrainConfig
from objnav_train.learner import Learner
from objnav_train.live_sampler import LiveSampler
from objnav_train.run import seeded_agent
from arg_types import positive_int  # bench/, the script's directory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--updates", type=positive_int, default=4, help="timed updates per measurement")
    ap.add_argument("--rounds", type=positive_int, default=4)
    args = ap.parse_args()
    cfg = TrainConfig()
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    agent = seeded_agent(cfg)
    learner = Learner(agent, cfg.ppo, None, np.random.default_rng(0))
    behaviour = copy.deepcopy(agent)  # what the sampler acts with
    sampler = LiveSampler(make_vector_env(cfg.env, cfg.workers, cfg.vector), behaviour, cfg.rollout, cfg.ppo.seq_len)
    sampler.start(list(range(cfg.workers)))
    steps = cfg.workers * cfg.rollout

    def learn(batch, threads: int) -> None:
        torch.set_num_threads(threads)
        learner.ppo_update(batch, 0)

    def sequential() -> float:
        t0 = time.perf_counter()
        for _ in range(args.updates):
            learn(sampler.collect()[0], cfg.threads)
            behaviour.load_state_dict(agent.state_dict())
        return time.perf_counter() - t0

    def overlapped(threads: int) -> float:
        pending = copy.deepcopy(sampler.collect()[0])  # the sampler reuses its storage: the learner gets a copy
        t0 = time.perf_counter()
        for _ in range(args.updates):
            thread = threading.Thread(target=learn, args=(pending, threads))
            thread.start()
            pending = copy.deepcopy(sampler.collect()[0])
            thread.join()
            behaviour.load_state_dict(agent.state_dict())
        spent = time.perf_counter() - t0
        learn(pending, cfg.threads)  # the last rollout, so every round learns what it collected
        return spent

    modes = {"sequential": sequential, "overlapped, learner on 2 threads": lambda: overlapped(2),
             "overlapped, learner on 1 thread": lambda: overlapped(1)}
    sequential()  # warm-up: scenes, goal fields, allocator
    times: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(args.rounds):
        for mode, run in modes.items():
            times[mode].append(run())
            torch.set_num_threads(cfg.threads)
    base = statistics.median(times["sequential"])
    print(f"CPU default, {cfg.workers} envs x {cfg.rollout} steps, {cfg.ppo.epochs} epochs; {args.updates} updates "
          f"per measurement, medians of {args.rounds} rounds:")
    for mode, t in times.items():
        m = statistics.median(t)
        print(f"  {mode:<34} {args.updates * steps / m:6,.0f} env steps/s ({base / m:.2f}x)")
    sampler.close()


if __name__ == "__main__":
    main()
