"""`objnav-record`: record rollouts of a scripted policy to MCAP, or re-simulate a recorded episode.

Flags are derived from `RecordConfig`'s fields (and its env's); `--config FILE.yaml` and
`--set KEY=VALUE` reach every field, reward coefficients included (`--set reward.r_expl=7`).
"""

from __future__ import annotations

import sys

from objnav_data.errors import ObjnavError
from objnav_data.recording.rollouts import RecordConfig, RecordingInterrupted, record, resimulate
from objnav_data.typed_config import Flag, OneLineParser, add_flags, flag_values, load_yaml, with_settings

FLAGS = [
    Flag("--out", ("out",), "recording directory (created)"),
    Flag("--sim", ("env.sim",), "embedded or thor"),
    Flag("--scenes", ("scenes",), "procedural or robothor-2021"),
    Flag("--dataset", ("env.dataset_dir",), "RoboTHOR-format episode directory (generated or the challenge's)"),
    Flag("--split", ("env.split",), "train, val, test or debug: the dataset split the episodes come from"),
    Flag("--episodes", ("episodes",), "episodes to record (a seeded sample of the split's; cycled past its size)"),
    Flag("--policy", ("policy",), "expert or random"),
    Flag("--reward", ("env.reward.scheme",), "reward scheme, with the study's coefficients"),
    Flag("--workers", ("workers",), "env processes recording at once"),
    Flag("--backend", ("backend",), "local (processes here) or ray (actors across a Ray cluster)"),
    Flag("--ray-address", ("ray_address",), "the Ray cluster to join (default: start Ray on this machine)"),
    Flag("--size", ("env.width", "env.height"), "frame width and height"),
    Flag("--image-codec", ("image_codec",), "raw, png or jpeg"),
    Flag("--compression", ("compression",), "MCAP chunk compression: none, zstd or lz4"),
    Flag("--flush-every", ("flush_every",), "steps per chunk: the most a kill can lose"),
    Flag("--writer", ("writer",), "auto, thread, process or inline: where the files are written (thread: on "
         "the recording's writer thread, off the stepping one; process: in a child process, cheaper for long "
         "recordings of small frames; auto, the default: process from 1,000 episodes of frames up to 128x128 "
         "with one worker, else thread)"),
    Flag("--num-scenes", ("env.procedural_scenes",), "procedural scenes when no --dataset is given"),
    Flag("--depth", ("env.depth",), "record depth frames too"),
    Flag("--max-steps", ("env.max_steps",), "actions before an episode is truncated (the task's: 500)"),
    Flag("--difficulty", ("env.difficulties",), "only episodes of these path-length difficulties"),
    Flag("--seed", ("seed",), "which episodes, and each one's noise and policy (seeded by its number): "
         "a seed records the same"),
]


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="objnav-record", description="Record ObjectNav rollouts to MCAP.")
    p.add_argument("--config", help="YAML RecordConfig; flags and --set override it")
    add_flags(p, RecordConfig, FLAGS)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, e.g. --set reward.r_expl=7 --set env.visibility_distance=1.5")
    p.add_argument("--resimulate", metavar="EPISODE.mcap",
                   help="replay a recorded episode's actions and check poses and frames match exactly")
    return p


def config_from_args(args) -> RecordConfig:
    cfg = load_yaml(RecordConfig, args.config) if args.config else RecordConfig()
    return with_settings(cfg, args.set, flag_values(RecordConfig, args, FLAGS))


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.resimulate:
            r = resimulate(args.resimulate)
            ok = r["poses_match"] and r["frames_match"]
            print(f"{args.resimulate}: {r['steps']} steps re-simulated; poses {'match' if r['poses_match'] else 'DIFFER'} "
                  f"(max error {r['max_pose_error']:.3g}), frames {'match' if r['frames_match'] else 'DIFFER'} "
                  f"(mean abs error {r['mean_frame_error']:.3g}, {r['image_codec']})")
            return 0 if ok else 1
        config = config_from_args(args)
        if not config.out:
            raise ObjnavError("--out DIR is required (or --resimulate FILE)")
        s = record(config)
    except ObjnavError as exc:
        print(f"objnav-record: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a vanished directory: the machine's trouble, said in one line
        print(f"objnav-record: error: cannot write {exc.filename or 'the recording'}: {exc.strerror or exc}; "
              "finished episodes are kept (make room, then `objnav-data repair` the directory)", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        if isinstance(exc, RecordingInterrupted):
            print(f"objnav-record: interrupted; the {exc.episodes} finished episodes are kept and indexed "
                  f"(`objnav-data repair {config.out}` ends an episode cut short, if there is one)", file=sys.stderr)
        else:
            print("objnav-record: interrupted; finished episodes are kept, run `objnav-data repair` on the "
                  "directory", file=sys.stderr)
        return 130
    print(f"recorded {s['episodes']} episodes, {s['steps']} steps in {s['seconds']:.1f} s "
          f"({s['setup_seconds']:.1f} s to start, then {s['recording_steps_per_second']:,.0f} steps/s): "
          f"success {s['success']:.3f}, SPL {s['spl']:.3f}, "
          f"{s['bytes'] / 1e6:.1f} MB ({s['bytes'] / max(s['steps'], 1) / 1e3:.1f} kB/step) -> {config.out}")
    for node, n in s.get("nodes", {}).items():
        print(f"  node {node[:12]}: {n['episodes']} episodes, {n['steps']} steps, "
              f"{n['steps_per_second']:,.0f} steps/s per worker-second")
    return 0


if __name__ == "__main__":
    sys.exit(main())
