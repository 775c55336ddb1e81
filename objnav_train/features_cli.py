"""`objnav-data features DIR --model rgb-resnet18`: store frozen-encoder features with a recording.

The encoder lives with the models (`objnav_train.features`); imported only when this runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("features", help="compute frozen-encoder features once and store them with a recording, "
                                        "so replay training skips the encoder")
    p.add_argument("directory", type=Path, help="a recording directory")
    p.add_argument("--model", default="rgb-resnet18", choices=["rgb-resnet18", "rgbd-resnet18"])
    p.add_argument("--encoder-weights", default="imagenet",
                   help="imagenet (local torch cache), PATH to a ResNet18 state dict, or random")
    p.add_argument("--batch", type=int, default=32, help="frames per encoder call")
    p.add_argument("--seed", type=int, default=0, help="torch seed (the weights of --encoder-weights random)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from objnav_train.features import compute_features

    s = compute_features(args.directory, args.model, args.encoder_weights, batch=args.batch, seed=args.seed)
    print(f"{s['folder']}: features of {s['episodes']} episodes ({s['computed_frames']} frames computed now); "
          f"{s['bytes_per_step']:,} bytes per step (float16 512x7x7), against "
          f"{s['recording_bytes_per_step']:,.0f} bytes per step for the episode files")
    return 0
