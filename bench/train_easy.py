"""A short CPU run of the `cnn` agent on the embedded simulator, then val success on easy episodes
against the uniform random policy (issue acceptance: clearly higher than random).

Run: .venv/bin/python bench/train_easy.py [--steps 300000] [--out runs/bench-easy] [--reward baseline] [--scenes 24]
Prints the success rates (and, with --init, that of the starting checkpoint on the same episodes) and
writes the training curves PNG into the run directory. PPO from a behaviour-cloned agent, critic first
(the BC agent from `bench/train_bc.py --out runs/bench-bc-easy --steps 180000`):
  .venv/bin/python bench/train_easy.py --out runs/pirl --init runs/bench-bc-easy/run --critic-warmup 20 \
      --lr 1e-4 --entropy 0.01 --scenes 64 --rollout 128 --steps 250000
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from objnav_data.env import EnvConfig, make_env
from objnav_data.env.rewards import reward_config
from objnav_data.env.policies import RandomPolicy, run_episode
from objnav_train.cli import load_agent
from objnav_train.config import TrainConfig
from objnav_train.evaluate import evaluate_agent, spread_indices
from objnav_train.plots import plot_run
from objnav_train.ppo import PPOConfig
from objnav_train.models import ModelConfig
from objnav_train.run import train
from arg_types import fraction, nonnegative_int, positive_float, positive_int  # bench/, the script's directory


def easy_env(reward: str, scenes: int = 24, n_actions: int = 6) -> EnvConfig:
    """The bench's task: 64x64 frames, easy episodes of procedural scenes, at most 200 steps."""
    return EnvConfig(reward=reward_config(reward), n_actions=n_actions, width=64, height=64, difficulties=("easy",),
                     procedural_scenes=scenes, episodes_per_scene=48, max_steps=200)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=positive_int, default=300_000)
    ap.add_argument("--out", default="runs/bench-easy")
    ap.add_argument("--reward", default="baseline")
    ap.add_argument("--scenes", type=positive_int, default=24, help="procedural train scenes")
    ap.add_argument("--episodes", type=positive_int, default=200, help="val episodes for the final comparison")
    ap.add_argument("--epochs", type=positive_int, default=4, help="PPO epochs per update")
    ap.add_argument("--workers", type=positive_int, default=8, help="env worker processes")
    ap.add_argument("--rollout", type=positive_int, default=64, help="steps per worker per update")
    ap.add_argument("--minibatches", type=positive_int, default=4)
    ap.add_argument("--entropy", type=fraction, default=0.02, help="entropy coefficient")
    ap.add_argument("--actions", type=positive_int, default=6, choices=(4, 6),
                    help="4: the variant without look actions")
    ap.add_argument("--norm-adv", action=argparse.BooleanOptionalAction, default=True,
                    help="advantage normalisation (on for the baseline, off for the study's proposed agents)")
    ap.add_argument("--initial-stop-prob", type=fraction, default=0.0,
                    help="Stop's probability under the initial policy (0: all actions equally likely)")
    ap.add_argument("--gae-lambda", type=fraction, default=0.95,
                    help="GAE lambda (1: Monte Carlo returns, unbiased whatever the critic knows)")
    ap.add_argument("--lr", type=positive_float, default=3e-4,
                    help="initial learning rate (decays linearly to 1%% of it)")
    ap.add_argument("--init", default=None, help="start from this run's (or checkpoint's) weights, e.g. a BC run")
    ap.add_argument("--init-encoder", default=None, help="take only the encoder's weights from this run")
    ap.add_argument("--freeze-encoder", action="store_true", help="keep the encoder fixed (with --init-encoder)")
    ap.add_argument("--critic-warmup", type=nonnegative_int, default=0,
                    help="first updates that train only the value head (for --init from a BC run, as PIRLNav)")
    args = ap.parse_args()
    cfg = TrainConfig(env=easy_env(args.reward, args.scenes, args.actions),
                      model=ModelConfig(name="cnn", freeze_encoder=args.freeze_encoder,
                                        initial_stop_prob=args.initial_stop_prob),
                      out=args.out, steps=args.steps, workers=args.workers, rollout=args.rollout, init=args.init,
                      init_encoder=args.init_encoder, checkpoint_every=20, val_every=50, val_episodes=96,
                      ppo=PPOConfig(lr=args.lr, lr_end=args.lr / 100, gae_lambda=args.gae_lambda,
                                   num_minibatches=args.minibatches, seq_len=64, epochs=args.epochs,
                                   entropy_coef=args.entropy, normalize_advantages=args.norm_adv,
                                   critic_warmup=args.critic_warmup))
    train(cfg)
    val = cfg.val_env()
    agent, _, _ = load_agent(Path(args.out))
    ours = evaluate_agent(agent, val, episodes=args.episodes, seed=4242)
    env = make_env(val)
    indices = spread_indices(len(env.episodes), args.episodes)
    rand = [run_episode(env, RandomPolicy(seed=1), options={"episode_index": k, "noise_seed": 4242 + k})
            for k in indices]
    stop = [run_episode(env, lambda e: e.action_names.index("Stop"), options={"episode_index": k}) for k in indices]
    start = ""
    if args.init:  # what PPO started from, on the same episodes and sampling seed
        first = evaluate_agent(load_agent(Path(args.init))[0], val, episodes=args.episodes, seed=4242)
        start = f"; the --init start {first['success']:.3f} (SPL {first['spl']:.3f})"
    print(f"val easy episodes ({len(indices)} of {len(env.episodes)}, spread over the scenes): trained cnn success "
          f"{ours['success']:.3f} (SPL {ours['spl']:.3f}){start}; uniform random "
          f"{np.mean([r['success'] for r in rand]):.3f}; Stop at once {np.mean([r['success'] for r in stop]):.3f}")
    print(f"curves: {plot_run(args.out)}")


if __name__ == "__main__":
    main()
