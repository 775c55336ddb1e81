"""`objnav-train`: train (`--source live`, or `--source replay DIR...`), `objnav-train eval RUN|CKPT`,
`objnav-train plot RUN`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from objnav_data.errors import ObjnavError

from objnav_train.config import TrainConfig, config_from_dict, config_to_dict, load_config, with_overrides, with_settings


def train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="objnav-train", description="Train ObjectNav agents with PPO "
                                "(subcommands: eval RUN|CKPT, plot RUN).")
    p.add_argument("--config", type=Path, help="YAML config (configs/*.yaml); flags override it")
    p.add_argument("--source", choices=["live", "replay"])
    p.add_argument("--sim", choices=["embedded", "thor"])
    p.add_argument("--model", choices=["rgb-resnet18", "rgbd-resnet18", "cnn"])
    p.add_argument("--encoder-weights", help="imagenet (local torch cache), PATH to a state dict, or random")
    p.add_argument("--reward")
    p.add_argument("--steps", type=int, help="environment steps in all")
    p.add_argument("--workers", type=int)
    p.add_argument("--rollout", type=int, help="steps per worker per update")
    p.add_argument("--record", help="record every rollout step to this recording directory")
    p.add_argument("--out", help="run directory")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue a run from its last checkpoint")
    p.add_argument("--seed", type=int)
    p.add_argument("--dataset-dir")
    p.add_argument("--size", type=int, help="frame width and height")
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--val-every", type=int)
    p.add_argument("--val-episodes", type=int)
    p.add_argument("--num-minibatches", type=int)
    p.add_argument("--init", help="start from this checkpoint's (or run directory's) agent weights")
    p.add_argument("--init-encoder", help="take only the encoder's weights from this checkpoint or run directory")
    p.add_argument("--freeze-encoder", action="store_true", default=None,
                   help="cnn: keep the encoder fixed (the ResNet18 models always do)")
    p.add_argument("--initial-stop-prob", type=float,
                   help="Stop's probability under the initial policy (default: all actions equally likely)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, e.g. --set n_actions=4 --set ppo.entropy_coef=0.02 "
                        "(repeatable; applied after the flags above)")
    r = p.add_argument_group("replay (--source replay DIR [DIR...])")
    r.add_argument("recordings", nargs="*", metavar="DIR", help="recording directories to train from")
    r.add_argument("--objective", choices=["ppo", "bc"],
                   help="ppo: PPO with the recorded log-probs and values; bc: behaviour cloning")
    r.add_argument("--inflection-weighting", action="store_true", default=None,
                   help="bc: weight N/n_I on steps whose action differs from the previous one")
    r.add_argument("--replay-batch", type=int, help="recorded steps per update (whole episodes)")
    r.add_argument("--features", action="store_true", default=None,
                   help="train on stored encoder features (objnav-data features DIR --model M)")
    return p


def eval_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="objnav-train eval")
    p.add_argument("target", type=Path, help="a run directory (its best checkpoint, else latest) or a .pt file")
    p.add_argument("--split", default="val", help="val, train, or both (side by side with the gap)")
    p.add_argument("--episodes", type=int, default=None,
                   help="at most this many episodes per split, spread evenly over its scenes")
    p.add_argument("--record", help="record the evaluation episodes here")
    p.add_argument("--greedy", action="store_true", help="argmax actions instead of sampling")
    p.add_argument("--out", type=Path, help="where to write the tables and the curve (default: RUN/eval)")
    return p


def run_train(argv: list[str]) -> int:
    args = train_parser().parse_args(argv)
    from objnav_train.trainer import Trainer

    if args.resume:
        path = args.resume / "config.yaml"
        cfg = load_config(path)
        resume = True
    else:
        cfg = load_config(args.config) if args.config else TrainConfig()
        resume = False
    cfg = with_overrides(cfg, source=args.source, sim=args.sim, model=args.model, encoder_weights=args.encoder_weights,
                         reward=args.reward, steps=args.steps, workers=args.workers, rollout=args.rollout,
                         record=args.record, out=args.out if not resume else str(args.resume), seed=args.seed,
                         dataset_dir=args.dataset_dir, width=args.size, height=args.size,
                         checkpoint_every=args.checkpoint_every, val_every=args.val_every,
                         val_episodes=args.val_episodes, ppo_num_minibatches=args.num_minibatches, init=args.init,
                         init_encoder=args.init_encoder, freeze_encoder=args.freeze_encoder,
                         initial_stop_prob=args.initial_stop_prob,
                         replay=tuple(args.recordings) or None, objective=args.objective,
                         inflection_weighting=args.inflection_weighting, replay_batch=args.replay_batch,
                         features=args.features)
    cfg = with_settings(cfg, args.set)
    if cfg.source == "live" and args.recordings:
        raise ObjnavError(f"recording directories {args.recordings} given with --source live; "
                          "add --source replay to train from them")
    import yaml

    trainer = Trainer(cfg)
    print("config:\n" + yaml.safe_dump(config_to_dict(trainer.cfg), sort_keys=False))
    result = trainer.train(resume=resume)
    unit = "recorded steps" if cfg.source == "replay" else "env steps"
    print(f"done: {result['updates']} updates, {result['env_steps']} {unit} -> {cfg.out} "
          f"(metrics.parquet, checkpoints/, objnav-train plot {cfg.out})")
    return 0


def load_agent(target: Path):
    import torch

    from objnav_train.models import ModelConfig, make_agent

    from objnav_train.trainer import checkpoint_path

    path = checkpoint_path(target)
    if not path.exists():
        raise ObjnavError(f"{target}: no checkpoint (checkpoints/best.pt or latest.pt)")
    state = torch.load(path, map_location="cpu", weights_only=False)
    mcfg = ModelConfig(**{**state["model"], "encoder_weights": "random"})  # weights come from the checkpoint
    agent = make_agent(mcfg)
    agent.load_state_dict(state["agent"])
    return agent, config_from_dict(state["config"]), path


def run_eval(argv: list[str]) -> int:
    args = eval_parser().parse_args(argv)
    from objnav_train.evaluate import breakdown_table, evaluate_agent, format_table, write_eval
    from objnav_train.trainer import env_config_for

    agent, cfg, path = load_agent(args.target)
    splits = ["train", "val"] if args.split == "both" else [args.split]
    rows = {}
    for split in splits:
        print(f"evaluating {path} on {split}...")
        r = evaluate_agent(agent, env_config_for(cfg, split=split, order="sequential"), episodes=args.episodes,
                           seed=cfg.seed + 777, greedy=args.greedy,
                           record=f"{args.record}/{split}" if args.record else None, log=print)
        rows[split] = r["rows"]
        print(f"{split}: success {r['success']:.3f}, SPL {r['spl']:.3f} over {r['episodes']} episodes")
    out = args.out or ((args.target if args.target.is_dir() else path.parent.parent) / "eval")
    print(format_table(breakdown_table(rows)))
    for p in write_eval(rows, out):
        print(f"wrote {p}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "eval":
            return run_eval(argv[1:])
        if argv and argv[0] == "plot":
            from objnav_train.plots import plot_run

            p = argparse.ArgumentParser(prog="objnav-train plot")
            p.add_argument("run", type=Path)
            p.add_argument("--out", type=Path)
            a = p.parse_args(argv[1:])
            print(f"wrote {plot_run(a.run, a.out)}")
            return 0
        return run_train(argv)
    except ObjnavError as exc:
        print(f"objnav-train: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("objnav-train: interrupted; resume with --resume RUN_DIR", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
