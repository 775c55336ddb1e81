"""`objnav-data generate --scenes N --episodes-per-scene M --out DIR`: procedural episode datasets."""

from __future__ import annotations

import argparse
from pathlib import Path

from objnav_data.errors import ObjnavError
from objnav_data.output_paths import output_dir
from objnav_data.sim.generate import generate_dataset


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help="write a RoboTHOR-format episode dataset of procedural scenes")
    p.add_argument("--scenes", type=int, default=20, help="scenes per split (default 20)")
    p.add_argument("--episodes-per-scene", type=int, default=50, help="default 50; targets cycle over the 12 types")
    p.add_argument("--splits", nargs="+", default=["train", "val"], choices=["train", "val"],
                   help="the splits to write (default: train val)")
    p.add_argument("--seed", type=int, default=0, help="the episodes' seed: their starts and targets (default 0)")
    p.add_argument("--out", type=Path, required=True, help="the dataset directory to write (SPLIT/episodes/)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.scenes < 1 or args.episodes_per_scene < 1:
        raise ObjnavError("--scenes and --episodes-per-scene must be at least 1")
    output_dir(args.out, "--out")
    for split in args.splits:  # another split may be added to a dataset; a split is never mixed with another
        episodes = args.out / split / "episodes"
        if episodes.is_dir() and (held := len(list(episodes.glob("*.json.gz")))):
            raise ObjnavError(f"--out {args.out}: {episodes} already holds {held} episode file{'s' * (held != 1)}; "
                              "generate into a new directory, or remove them first (never a mix of two runs)")
    written = generate_dataset(args.out, args.scenes, args.episodes_per_scene, tuple(args.splits), args.seed)
    for split, n in written.items():
        print(f"{split}: {n} episodes in {args.scenes} scenes -> {args.out / split / 'episodes'}")
    return 0
