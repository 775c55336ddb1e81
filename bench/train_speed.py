"""Trainer speed for the `cnn` model with 2 env workers: env steps/s while collecting rollouts and
learner samples/s in the PPO update (each sample seen once per epoch); then the same learner fed
from the recording of that live run (`--source replay`, PPO and BC), with the share of time it
waited for the reader.

Run: .venv/bin/python bench/train_speed.py [--updates 6] [--size 64]
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace

import numpy as np

from objnav_data.env import EnvConfig
from objnav_data.env.rewards import reward_config
from objnav_train.config import ReplayConfig, TrainConfig
from objnav_train.ppo import PPOConfig
from objnav_train.run import train


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--updates", type=int, default=6)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--rollout", type=int, default=128)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        env = EnvConfig(width=args.size, height=args.size, procedural_scenes=2,
                        reward=reward_config("explore-till-seen-count"))
        cfg = TrainConfig(out=tmp, workers=2, rollout=args.rollout, steps=2 * args.rollout * args.updates,
                          checkpoint_every=10**6, val_episodes=2, env=env, ppo=PPOConfig(num_minibatches=2, seq_len=64))
        rows = train(replace(cfg, record=f"{tmp}/rec"), log=lambda *_: None)["rows"][1:]
        env = np.median([r["env_steps_per_s"] for r in rows])  # the first update warms the envs up
        learn = np.median([r["learner_samples_per_s"] for r in rows])
        print(f"live: cnn, 2 workers, {args.size}x{args.size}, rollout {args.rollout}: env steps/s {env:,.0f} "
              f"(collecting, policy forward included), learner samples/s {learn:,.0f} (4 epochs, sequences of 64), "
              f"median of {len(rows)} updates")
        for objective in ("ppo", "bc"):
            rcfg = replace(cfg, out=f"{tmp}/replay-{objective}", source="replay", steps=cfg.batch * args.updates,
                           replay=ReplayConfig(recordings=(f"{tmp}/rec",), objective=objective, batch=cfg.batch))
            rows = train(rcfg, log=lambda *_: None)["rows"][1:]
            learn = np.median([r["learner_samples_per_s"] for r in rows])
            wait = np.median([r["replay_wait_fraction"] for r in rows])
            pad = np.median([r["padding_fraction"] for r in rows])
            print(f"replay {objective}: learner samples/s {learn:,.0f} "
                  f"({'4 epochs' if objective == 'ppo' else '1 pass'}, whole episodes packed, padding {pad:.0%}), "
                  f"waiting for the reader {wait:.1%} of the time, median of {len(rows)} updates")


if __name__ == "__main__":
    main()
