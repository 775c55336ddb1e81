"""Behaviour cloning from expert recordings of the embedded simulator, then val success against
the uniform random policy (issue acceptance: clearly above random).

Run: .venv/bin/python bench/train_bc.py [--episodes 200] [--steps 200000] [--out runs/bench-bc]
Records `--episodes` expert episodes on procedural train scenes (once; reused when present),
trains the `cnn` agent with `--objective bc` and inflection weighting, evaluates on val episodes
of the same difficulties (the run takes them from the recording).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from objnav_data.env import EnvConfig, make_env
from objnav_data.env.policies import RandomPolicy, run_episode
from objnav_data.recording.rollouts import RecordConfig, record
from objnav_train.cli import load_agent
from objnav_train.config import ReplayConfig, TrainConfig
from objnav_train.evaluate import evaluate_agent
from objnav_train.plots import plot_run
from objnav_train.ppo import PPOConfig
from objnav_train.run import train
from arg_types import positive_float, positive_int  # bench/, the script's directory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=positive_int, default=200, help="expert episodes to record")
    ap.add_argument("--scenes", type=positive_int, default=24, help="procedural train scenes they come from")
    ap.add_argument("--size", type=positive_int, default=64)
    ap.add_argument("--steps", type=positive_int, default=200_000, help="recorded steps consumed by the learner")
    ap.add_argument("--no-inflection", action="store_true")
    ap.add_argument("--val", type=positive_int, default=96, help="val episodes for the comparison")
    ap.add_argument("--out", default="runs/bench-bc")
    ap.add_argument("--difficulty", nargs="+", default=["easy"], choices=["easy", "medium", "hard", "all"],
                    help="episodes recorded and evaluated (default easy, as bench/train_easy.py)")
    ap.add_argument("--batch", type=positive_int, default=256, help="recorded steps per update (two minibatches)")
    ap.add_argument("--lr", type=positive_float, default=1e-3)
    ap.add_argument("--val-every", type=positive_int, default=150, help="updates between validations")
    ap.add_argument("--threads", type=positive_int, default=2, help="torch threads")
    args = ap.parse_args()
    out = Path(args.out)
    rec = out / "expert"
    if not (rec / "index.parquet").exists():
        difficulties = () if "all" in args.difficulty else tuple(args.difficulty)
        env = EnvConfig(split="train", width=args.size, height=args.size, procedural_scenes=args.scenes,
                        max_steps=200, difficulties=difficulties)
        s = record(RecordConfig(out=str(rec), episodes=args.episodes, seed=11, env=env))
        print(f"recorded {s['episodes']} expert episodes, {s['steps']} steps, success {s['success']:.3f}")
    replay = ReplayConfig(recordings=(str(rec),), objective="bc", inflection_weighting=not args.no_inflection,
                          batch=args.batch)
    cfg = TrainConfig(out=str(out / "run"), source="replay", replay=replay, steps=args.steps,
                      val_every=args.val_every, val_episodes=48, checkpoint_every=50, seed=0, threads=args.threads,
                      ppo=PPOConfig(num_minibatches=2, lr=args.lr))
    val = train(cfg)["config"].val_env()
    agent, _, _ = load_agent(out / "run")
    ours = evaluate_agent(agent, val, episodes=args.val, seed=4242)
    env = make_env(val)
    rand = [run_episode(env, RandomPolicy(seed=1), options={"episode_index": k}) for k in
            range(min(args.val, len(env.episodes)))]
    by = {d: [r["success"] for r in ours["rows"] if r["difficulty"] == d] for d in ("easy", "medium", "hard")}
    print(f"val episodes: BC cnn success {ours['success']:.3f} (SPL {ours['spl']:.3f}) over {ours['episodes']} "
          f"({', '.join(f'{d} {np.mean(v):.3f} of {len(v)}' for d, v in by.items() if v)}); "
          f"uniform random success {np.mean([r['success'] for r in rand]):.3f} over {len(rand)}")
    print(f"curves: {plot_run(out / 'run')}")


if __name__ == "__main__":
    main()
