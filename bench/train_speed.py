"""Training throughput on this machine: end-to-end env steps/s of live PPO on the CPU default
config (collect + learn, 4 epochs), collection alone, learner samples/s, a profile in ms per
1,024 env steps, the time to the first update; then Stable-Baselines3's PPO (`MultiInputPolicy`,
feed-forward) and sb3-contrib's RecurrentPPO (LSTM) on the same envs, rollout, minibatches and
epochs as the yardsticks, in the same run; then replay PPO and BC on a recording of a live run.

Run: .venv/bin/python bench/train_speed.py [--updates 30] [--envs 32] [--rollout 32] [--no-sb3] [--init CHECKPOINT]
     [--precision auto|float32|bfloat16]
SB3 and sb3-contrib are installed into the venv on demand (pip), for this bench only.
Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import numpy as np

from objnav_data.env.rewards import reward_config
from objnav_train.config import ReplayConfig, TrainConfig
from objnav_train.models import resolve_precision
from objnav_train.run import train

from on_demand import have  # bench/, the script's directory
from machine import describe  # bench/, as on_demand
from arg_types import positive_int  # bench/, the script's directory

PROFILE = [("env step (sim, rewards, vector env)", "time_env_s"), ("policy forward (rollout)", "time_policy_s"),
           ("storage, RND, bookkeeping (rollout)", "rollout_other"), ("GAE", "time_advantages_s"),
           ("learner forward and losses", "learn_forward"), ("learner backward", "time_backward_s"),
           ("optimizer (clip, Adam)", "time_optimizer_s"), ("metrics, progress, checkpoints", "loop_other")]


def live(cfg: TrainConfig) -> dict:
    stamps: list[float] = []
    t0 = time.perf_counter()
    result = train(cfg, log=lambda line: stamps.append(time.perf_counter()) if line.startswith("[") else None)
    # (progress lines only: the last update's validation is not an update's cost)
    rows = result["rows"][2:]  # after two updates of warm-up (scene loading, goal fields)
    n = cfg.workers * cfg.rollout
    wall = stamps[-1] - stamps[1]
    per = 1024 / n * 1e3  # seconds per update -> ms per 1,024 env steps
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k.startswith("time_")}
    med["rollout_other"] = med["time_collect_s"] - med["time_env_s"] - med["time_policy_s"]
    med["learn_forward"] = (med["time_learn_s"] - med["time_advantages_s"] - med["time_backward_s"]
                            - med["time_optimizer_s"])
    gaps = np.diff(stamps[1:])  # each update's own wall time, from update 3 on
    # what an update spends outside collecting and learning, update by update (a mean wall time less
    # the medians of its parts could come out below zero)
    med["loop_other"] = float(np.median([g - r["time_collect_s"] - r["time_learn_s"] for g, r in zip(gaps, rows)])) \
        if len(gaps) == len(rows) else wall / len(rows) - med["time_collect_s"] - med["time_learn_s"]
    return {"end_to_end": n * len(rows) / wall, "first_update_s": stamps[0] - t0,
            "collect": n / med["time_collect_s"], "learner": n * cfg.ppo.epochs / med["time_learn_s"],
            "profile": {label: med[key] * per for label, key in PROFILE}, "result": result}


def sb3(cfg: TrainConfig, updates: int, recurrent: bool = False) -> float | None:
    """SB3 PPO's (or sb3-contrib RecurrentPPO's, LSTM) end-to-end env steps/s on the same envs
    (shared scenes, as ours) and batch sizes."""
    if not have("stable_baselines3", "stable-baselines3") or (recurrent and not have("sb3_contrib", "sb3-contrib")):
        return None
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from objnav_data.env import episode_set_for, make_env

    torch.set_num_threads(cfg.threads)
    episodes, scenes = episode_set_for(cfg.env), {}
    venv = DummyVecEnv([lambda k=k: make_env(replace(cfg.env, seed=cfg.seed + 1000 * k), episodes=episodes,
                                             scene_cache=scenes) for k in range(cfg.workers)])
    n = cfg.workers * cfg.rollout
    if recurrent:
        from sb3_contrib import RecurrentPPO as PPO  # noqa: N814  (the same constructor)

        policy = "MultiInputLstmPolicy"
    else:
        policy = "MultiInputPolicy"
    model = PPO(policy, venv, n_steps=cfg.rollout, batch_size=n // cfg.ppo.num_minibatches,
                n_epochs=cfg.ppo.epochs, learning_rate=cfg.ppo.lr, seed=cfg.seed, verbose=0, device="cpu")

    class Stamps(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t: list[float] = []

        def _on_rollout_start(self) -> None:
            self.t.append(time.perf_counter())

        def _on_step(self) -> bool:
            return True

    stamps = Stamps()
    model.learn(total_timesteps=n * updates, callback=stamps)
    params = sum(p.numel() for p in model.policy.parameters())
    rate = n * (len(stamps.t) - 3) / (stamps.t[-1] - stamps.t[2])
    print(f"{'sb3-contrib RecurrentPPO' if recurrent else 'SB3 PPO'} ({policy}, {params:,} parameters, "
          f"DummyVecEnv of {cfg.workers} envs): "
          f"{rate:,.0f} env steps/s end to end (updates 3-{len(stamps.t)})")
    venv.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--updates", type=positive_int, default=30)
    ap.add_argument("--envs", type=positive_int, default=32)
    ap.add_argument("--rollout", type=positive_int, default=32)
    ap.add_argument("--no-sb3", action="store_true")
    ap.add_argument("--precision", choices=("auto", "float32", "bfloat16"), default="auto",
                    help="model.precision (the CPU default: auto, bfloat16 where the CPU has it natively)")
    ap.add_argument("--init", help="start from this checkpoint's weights (e.g. the 1M-step run's last, whose "
                    "episodes are ~2 steps: the regime most of a long run is in, resets in most env steps)")
    args = ap.parse_args()
    print(describe(), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        base = TrainConfig()
        cfg = replace(base, out=f"{tmp}/live", workers=args.envs, rollout=args.rollout,
                      steps=args.envs * args.rollout * args.updates, checkpoint_every=10**6, val_episodes=2,
                      env=replace(base.env, reward=reward_config("explore-till-seen-count")), init=args.init,
                      model=replace(base.model, precision=args.precision))
        r = live(cfg)
        print(f"objnav-train, CPU default (cnn {cfg.model.cnn_encoder} encoder, GRU {cfg.model.hidden}, "
              f"{resolve_precision(cfg.model.precision)}, "
              f"{cfg.env.width}x{cfg.env.height}, {cfg.workers} envs {cfg.vector} x {cfg.rollout} steps, "
              f"{cfg.ppo.epochs} epochs x {cfg.ppo.num_minibatches} minibatches, {cfg.threads} threads):")
        print(f"  end to end {r['end_to_end']:,.0f} env steps/s; collection alone {r['collect']:,.0f} env steps/s; "
              f"learner {r['learner']:,.0f} samples/s; first update after {r['first_update_s']:.1f} s")
        print("  profile, ms per 1,024 env steps (medians over updates 3-):")
        for label, ms in r["profile"].items():
            print(f"    {label:<40} {ms:7.1f}")
        print(f"    {'total':<40} {sum(r['profile'].values()):7.1f}")
        if not args.no_sb3:
            rate = sb3(cfg, args.updates)
            if rate:
                print(f"  objnav-train / SB3 PPO: {r['end_to_end'] / rate:.2f}x")
            rate = sb3(cfg, max(args.updates // 3, 5), recurrent=True)
            if rate:
                print(f"  objnav-train / sb3-contrib RecurrentPPO: {r['end_to_end'] / rate:.2f}x")
        rec_cfg = replace(cfg, out=f"{tmp}/rec-run", record=f"{tmp}/rec", steps=cfg.batch * 4)
        train(rec_cfg, log=lambda *_: None)
        for objective in ("ppo", "bc"):
            rcfg = replace(cfg, out=f"{tmp}/replay-{objective}", source="replay", steps=cfg.batch * 6,
                           replay=ReplayConfig(recordings=(f"{tmp}/rec",), objective=objective, batch=cfg.batch))
            rows = train(rcfg, log=lambda *_: None)["rows"][1:]
            learn = np.median([x["learner_samples_per_s"] for x in rows])
            wait = np.median([x["replay_wait_fraction"] for x in rows])
            pad = np.median([x["padding_fraction"] for x in rows])
            print(f"replay {objective}: learner samples/s {learn:,.0f} "
                  f"({'4 epochs' if objective == 'ppo' else '1 pass'}, whole episodes packed, padding {pad:.0%}), "
                  f"waiting for the reader {wait:.1%} of the time, median of {len(rows)} updates")


if __name__ == "__main__":
    main()
