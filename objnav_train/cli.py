"""`objnav-train`: train (`--source live`, or `--source replay DIR...`), `objnav-train eval RUN|CKPT`,
`objnav-train plot RUN`, `objnav-train features DIR`.

Flags are derived from `TrainConfig`'s fields; `--config FILE.yaml` and `--set KEY=VALUE` reach
every field (`--set reward.r_expl=7`, `--set env.n_actions=4`, `--set ppo.entropy_coef=0.02`).
Every bad input is one line on stderr and exit status 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

from objnav_data.errors import ObjnavError
from objnav_data.output_paths import output_dir, output_file
from objnav_data.recording.rollouts import refuse_existing
from objnav_data.typed_config import Flag, OneLineParser, add_flags, flag_values, to_dict, with_settings

from .checkpoint import load_agent
from .config import TrainConfig, load_config, load_run_config, with_precision_resolved

FLAGS = [
    Flag("--source", ("source",), "live or replay"),
    Flag("--sim", ("env.sim",), "embedded or thor"),
    Flag("--model", ("model.name",), "rgb-resnet18, rgbd-resnet18 or cnn"),
    Flag("--encoder-weights", ("model.encoder_weights",), "imagenet (local torch cache), PATH, or random"),
    Flag("--reward", ("env.reward.scheme",), "reward scheme, with the study's coefficients"),
    Flag("--steps", ("steps",), "environment steps in all"),
    Flag("--workers", ("workers",), "environments stepped at once (the study: 32)"),
    Flag("--backend", ("backend",), "local, or ray: env workers as actors across a Ray cluster"),
    Flag("--ray-address", ("ray_address",), "the Ray cluster to join (default: start Ray on this machine)"),
    Flag("--rollout", ("rollout",), "steps per worker per update"),
    Flag("--record", ("record",), "record every rollout step to this recording directory"),
    Flag("--out", ("out",), "run directory"),
    Flag("--seed", ("seed",), "the run's seed"),
    Flag("--dataset-dir", ("env.dataset_dir",), "RoboTHOR-format episodes"),
    Flag("--size", ("env.width", "env.height"), "frame width and height"),
    Flag("--checkpoint-every", ("checkpoint_every",), "updates"),
    Flag("--val-every", ("val_every",), "updates (0: only at the end)"),
    Flag("--val-episodes", ("val_episodes",), "val episodes at each checkpoint's validation (spread over the split)"),
    Flag("--num-minibatches", ("ppo.num_minibatches",), "minibatches per PPO epoch"),
    Flag("--init", ("init",), "start from this checkpoint's (or run directory's) agent weights"),
    Flag("--init-encoder", ("init_encoder",), "take only the encoder's weights from this checkpoint or run"),
    Flag("--freeze-encoder", ("model.freeze_encoder",), "cnn: keep the encoder fixed"),
    Flag("--initial-stop-prob", ("model.initial_stop_prob",), "Stop's probability under the initial policy"),
]
REPLAY_FLAGS = [
    Flag("--objective", ("replay.objective",), "ppo (recorded log-probs and values) or bc (behaviour cloning)"),
    Flag("--inflection-weighting", ("replay.inflection_weighting",), "bc: weight N/n_I where the action changes"),
    Flag("--replay-batch", ("replay.batch",), "recorded steps per update (whole episodes)"),
    Flag("--features", ("replay.features",), "train on stored encoder features (objnav-train features DIR)"),
]


def train_parser() -> OneLineParser:
    p = OneLineParser(prog="objnav-train", description="Train ObjectNav agents with PPO "
                      "(subcommands: eval RUN|CKPT, plot RUN, features DIR).")
    p.add_argument("--config", type=Path, help="YAML TrainConfig (configs/*.yaml); flags and --set override it")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue a run from its last checkpoint")
    p.add_argument("--until-update", type=int, metavar="N",
                   help="stop after update N, checkpointed (continue later with --resume RUN_DIR)")
    add_flags(p, TrainConfig, FLAGS)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, e.g. --set env.n_actions=4 --set reward.r_expl=7 "
                        "(repeatable; applied after the flags)")
    r = p.add_argument_group("replay (--source replay DIR [DIR...])")
    r.add_argument("recordings", nargs="*", metavar="DIR", help="recording directories to train from")
    add_flags(r, TrainConfig, REPLAY_FLAGS)
    return p


def config_from_args(args) -> tuple[TrainConfig, bool]:
    """The run's config: YAML (or the resumed run's), then the flags, then `--set`; and whether it resumes.

    A resumed run keeps its own config: settings given with `--resume` must agree with it (a
    changed reward or budget would not continue the run exactly, so it is refused, not applied)."""
    given = flag_values(TrainConfig, args, FLAGS + REPLAY_FLAGS)
    if args.recordings:
        given.append(("replay.recordings", list(args.recordings), "DIR"))
    if not args.resume:
        return with_settings(load_config(args.config) if args.config else TrainConfig(), args.set, given), False
    if args.out is not None and Path(args.out).resolve() != args.resume.resolve():
        raise ObjnavError(f"--resume {args.resume} with --out {args.out}: a resumed run stays in its own directory; "
                          "leave --out out")
    saved = args.resume / "config.yaml"
    if not saved.is_file():
        raise ObjnavError(f"--resume {args.resume}: no config.yaml (not a training run directory?)")
    cfg = with_settings(load_run_config(saved), [], [("out", str(args.resume), "--resume")])
    asked = with_precision_resolved(with_settings(load_config(args.config) if args.config else cfg, args.set, given))
    changed = [f"{k} ({a!r} in the run, {b!r} given)" for k, (a, b) in _differences(to_dict(cfg), to_dict(asked))
               if k != "out"]
    if changed:
        raise ObjnavError(f"--resume {args.resume} continues the run as configured; given settings differ from its "
                          f"config.yaml: {'; '.join(changed[:4])}{' ...' if len(changed) > 4 else ''}. Leave them "
                          "out, or start a new run (--init RUN starts one from this run's weights)")
    return cfg, True


def _differences(a: dict, b: dict, prefix: str = ""):
    """(dotted key, (value in a, value in b)) where two config trees differ."""
    for key in a:
        if isinstance(a[key], dict) and isinstance(b.get(key), dict):
            yield from _differences(a[key], b[key], f"{prefix}{key}.")
        elif a[key] != b.get(key):
            yield f"{prefix}{key}", (a[key], b.get(key))


def refuse_existing_run(out: Path) -> None:
    """A new run never writes over another: its checkpoints and metrics would be mixed with this one's."""
    held = [name for name in ("checkpoints", "metrics.parquet") if (out / name).exists()]
    if held:
        raise ObjnavError(f"--out {out}: already holds a training run ({', '.join(held)}); continue it with "
                          f"--resume {out}, or train into a new directory")


def run_train(argv: list[str]) -> int:
    from .run import train

    args = train_parser().parse_args(argv)
    if args.until_update is not None and args.until_update < 1:
        raise ObjnavError(f"--until-update {args.until_update}: must be at least 1")
    cfg, resume = config_from_args(args)
    output_dir(cfg.out, "--out")
    explicit = ()
    if not resume:
        refuse_existing_run(Path(cfg.out))
        explicit = tuple(key for key, _, _ in flag_values(TrainConfig, args, FLAGS)) + \
            tuple(item.partition("=")[0] for item in args.set)
    if cfg.record:
        output_dir(cfg.record, "--record")
        if not resume:
            refuse_existing(Path(cfg.record), "--record")
    result = train(cfg, resume=resume, until_update=args.until_update, explicit=explicit)
    unit = "recorded steps" if cfg.source == "replay" else "env steps"
    print(f"done: {result['updates']} updates, {result['env_steps']} {unit} -> {cfg.out} "
          f"(metrics.parquet, checkpoints/, objnav-train plot {cfg.out})")
    return 0


def eval_parser() -> OneLineParser:
    p = OneLineParser(prog="objnav-train eval")
    p.add_argument("target", type=Path, help="a run directory (its best checkpoint, else latest) or a .pt file")
    p.add_argument("--split", default="val", choices=["val", "train", "both"],
                   help="val, train, or both (side by side with the gap)")
    p.add_argument("--episodes", type=int, default=None,
                   help="at most this many episodes per split, spread evenly over its scenes")
    p.add_argument("--record", help="record the evaluation episodes here")
    p.add_argument("--greedy", action="store_true", help="argmax actions instead of sampling")
    p.add_argument("--out", type=Path, help="where to write the tables and the curve (default: RUN/eval)")
    return p


def run_eval(argv: list[str]) -> int:
    args = eval_parser().parse_args(argv)
    from .evaluate import breakdown_table, evaluate_agent, format_table, write_eval

    if args.episodes is not None and args.episodes < 1:
        raise ObjnavError(f"--episodes {args.episodes}: must be at least 1 (or left out for all)")
    if args.out is not None:
        output_dir(args.out, "--out")
    if args.record:
        output_dir(args.record, "--record")
    splits = ["train", "val"] if args.split == "both" else [args.split]
    if args.record:  # one recording per split evaluated, in DIR/SPLIT; never inside another recording
        for d in (Path(args.record), *(Path(args.record) / split for split in splits)):
            refuse_existing(d, "--record")
    agent, cfg, path = load_agent(args.target)
    rows = {}
    for split in splits:
        print(f"evaluating {path} on {split}...")
        r = evaluate_agent(agent, cfg.val_env(split), episodes=args.episodes, seed=cfg.seed + 777, greedy=args.greedy,
                           record=f"{args.record}/{split}" if args.record else None, log=print)
        rows[split] = r["rows"]
        print(f"{split}: success {r['success']:.3f}, SPL {r['spl']:.3f} over {r['episodes']} episodes")
    out = args.out or ((args.target if args.target.is_dir() else path.parent.parent) / "eval")
    print(format_table(breakdown_table(rows)))
    for p in write_eval(rows, out):
        print(f"wrote {p}")
    return 0


def run_plot(argv: list[str]) -> int:
    from .plots import plot_run

    p = OneLineParser(prog="objnav-train plot")
    p.add_argument("run", type=Path, help="a training run directory")
    p.add_argument("--out", type=Path, help="the figure (.png, .svg or .pdf; default RUN/training_curves.png)")
    a = p.parse_args(argv)
    if a.out is not None:
        output_file(a.out, (".png", ".svg", ".pdf"), "--out")
    print(f"wrote {plot_run(a.run, a.out)}")
    return 0


def run_features(argv: list[str]) -> int:
    from .features import compute_features

    p = OneLineParser(prog="objnav-train features", description="compute frozen-encoder features once and store "
                      "them with a recording, so replay training skips the encoder")
    p.add_argument("directory", type=Path, help="a recording directory")
    p.add_argument("--model", default="rgb-resnet18", choices=["rgb-resnet18", "rgbd-resnet18"],
                   help="the frozen encoder's agent (default rgb-resnet18)")
    p.add_argument("--encoder-weights", default="imagenet",
                   help="imagenet (local torch cache), PATH to a ResNet18 state dict, or random")
    p.add_argument("--batch", type=int, default=32, help="frames per encoder call")
    p.add_argument("--seed", type=int, default=0, help="torch seed (the weights of --encoder-weights random)")
    a = p.parse_args(argv)
    if a.batch < 1:
        raise ObjnavError(f"--batch {a.batch}: must be at least 1")
    s = compute_features(a.directory, a.model, a.encoder_weights, batch=a.batch, seed=a.seed)
    print(f"{s['folder']}: features of {s['episodes']} episodes ({s['computed_frames']} frames computed now); "
          f"{s['bytes_per_step']:,} bytes per step (float16 512x7x7), against "
          f"{s['recording_bytes_per_step']:,.0f} bytes per step for the episode files")
    return 0


def run_study_cli(argv: list[str]) -> int:
    from .study import STUDY_SCHEMES, StudySettings, format_table, run_study

    p = OneLineParser(prog="objnav-train study", description="every reward scheme x seed on one task at an equal "
                      "budget, resumable run by run; tables with 95%% confidence intervals, curves, trajectories")
    p.add_argument("config", type=Path, help="the task's TrainConfig YAML (its reward scheme is replaced per run)")
    p.add_argument("--out", type=Path, required=True, help="the study directory (re-run the command to continue)")
    p.add_argument("--seeds", type=int, default=3, help="runs per scheme, each its own seed (default 3)")
    p.add_argument("--schemes", default=",".join(STUDY_SCHEMES), help="comma-separated reward schemes")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--until-update", type=int, help="stop the first unfinished run at this update (continue "
                                                    "later with the same command)")
    p.add_argument("--train-episodes", type=int, default=200, help="train episodes evaluated for the gap")
    p.add_argument("--trajectories", type=int, default=4, help="val episodes drawn per scheme")
    p.add_argument("--report", action="store_true", help="train nothing: tables and figures of the runs "
                                                          "finished so far")
    p.add_argument("--parallel", type=int, default=1, help="runs trained at once, one process each (2 on a "
                                                           "2-core machine, with --set threads=1)")
    a = p.parse_args(argv)
    if a.until_update is not None and a.until_update < 1:
        raise ObjnavError(f"--until-update {a.until_update}: must be at least 1")
    for flag, value in (("--train-episodes", a.train_episodes), ("--trajectories", a.trajectories)):
        if value < 1:
            raise ObjnavError(f"{flag} {value}: must be at least 1")
    base = with_settings(load_config(a.config), a.set, [])
    output_dir(a.out, "--out")
    settings = StudySettings(out=str(a.out), schemes=tuple(s.strip() for s in a.schemes.split(",") if s.strip()),
                             seeds=a.seeds, train_episodes=a.train_episodes, trajectories=a.trajectories,
                             parallel=a.parallel)
    result = run_study(base, settings, until_update=a.until_update, report=a.report)
    if result:
        print(format_table(result["rows"]))
    return 0


SUBCOMMANDS = {"eval": run_eval, "plot": run_plot, "features": run_features, "study": run_study_cli}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    try:
        return SUBCOMMANDS[name](argv[1:]) if name else run_train(argv)
    except ObjnavError as exc:
        print(f"objnav-train{' ' + name if name else ''}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a vanished directory
        kept = "" if name else "; the last checkpoint is kept (make room, then --resume RUN_DIR)"
        print(f"objnav-train{' ' + name if name else ''}: error: cannot write {exc.filename or 'the run'}: "
              f"{exc.strerror or exc}{kept}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("objnav-train: interrupted; resume with --resume RUN_DIR", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
