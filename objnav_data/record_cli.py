"""`objnav-record`: record rollouts of a scripted policy to MCAP, or re-simulate a recorded episode."""

from __future__ import annotations

import argparse
import sys

from .errors import ObjnavError
from .record import RecordConfig, record, resimulate
from .recorder import COMPRESSIONS, IMAGE_CODECS
from .rewards import SCHEMES


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="objnav-record", description="Record ObjectNav rollouts to MCAP.")
    p.add_argument("--out", help="recording directory (created)")
    p.add_argument("--sim", default="embedded", choices=["embedded", "thor"])
    p.add_argument("--scenes", default="procedural", choices=["procedural", "robothor-2021"])
    p.add_argument("--dataset", help="RoboTHOR-format episode directory (generated or the challenge's)")
    p.add_argument("--split", default="val")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--policy", default="expert", choices=["expert", "random"])
    p.add_argument("--reward", default="sparse", choices=SCHEMES)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--size", type=int, default=224, help="frame width and height (default 224)")
    p.add_argument("--image-codec", default="raw", choices=IMAGE_CODECS)
    p.add_argument("--compression", default="none", choices=list(COMPRESSIONS), help="MCAP chunk compression")
    p.add_argument("--flush-every", type=int, default=4, help="steps per chunk: the most a kill can lose")
    p.add_argument("--num-scenes", type=int, default=8, help="procedural scenes when no --dataset is given")
    p.add_argument("--depth", action="store_true", help="record depth frames too")
    p.add_argument("--max-steps", type=int, default=500)
    p.add_argument("--difficulty", nargs="+", choices=["easy", "medium", "hard"],
                   help="only episodes of these path-length difficulties")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resimulate", metavar="EPISODE.mcap",
                   help="replay a recorded episode's actions and check poses and frames match exactly")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.resimulate:
            r = resimulate(args.resimulate)
            ok = r["poses_match"] and r["frames_match"]
            print(f"{args.resimulate}: {r['steps']} steps re-simulated; poses {'match' if r['poses_match'] else 'DIFFER'} "
                  f"(max error {r['max_pose_error']:.3g}), frames {'match' if r['frames_match'] else 'DIFFER'} "
                  f"(mean abs error {r['mean_frame_error']:.3g}, {r['image_codec']})")
            return 0 if ok else 1
        if not args.out:
            raise ObjnavError("--out DIR is required (or --resimulate FILE)")
        config = RecordConfig(out=args.out, sim=args.sim, scenes=args.scenes, dataset=args.dataset, split=args.split,
                              episodes=args.episodes, policy=args.policy, reward=args.reward, workers=args.workers,
                              size=args.size, image_codec=args.image_codec, compression=args.compression,
                              flush_every=args.flush_every, seed=args.seed, num_scenes=args.num_scenes,
                              depth=args.depth, max_steps=args.max_steps,
                              difficulties=tuple(args.difficulty or ()))
        s = record(config)
    except ObjnavError as exc:
        print(f"objnav-record: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("objnav-record: interrupted; finished episodes are kept, run `objnav-data repair` on the directory",
              file=sys.stderr)
        return 130
    print(f"recorded {s['episodes']} episodes, {s['steps']} steps in {s['seconds']:.1f} s "
          f"({s['steps_per_second']:,.0f} steps/s): success {s['success']:.3f}, SPL {s['spl']:.3f}, "
          f"{s['bytes'] / 1e6:.1f} MB ({s['bytes'] / max(s['steps'], 1) / 1e3:.1f} kB/step) -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
