"""`objnav-data lengths DATASET_DIR --splits train val --out FIG.png`: path-length histograms."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from objnav_data.dataset.episodes import load_split
from objnav_data.errors import DatasetError
from objnav_data.output_paths import output_file
from objnav_data.dataset.length_figure import plot_lengths
from objnav_data.dataset.task import TARGET_TYPES


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lengths", help="per-target histograms of shortest path length, split against split")
    p.add_argument("dataset_dir", type=Path)
    p.add_argument("--splits", nargs="+", default=["train", "val"], help="splits to compare (default: train val)")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.set_defaults(run=run)


def split_lengths(dataset_dir: Path, split: str) -> dict[str, np.ndarray]:
    episodes = load_split(dataset_dir, split)
    if not episodes:
        raise DatasetError(f"{dataset_dir}/{split}: no episodes (its files hold empty lists); choose splits that "
                           "have some")
    if any(e.shortest_path_length is None for e in episodes):
        raise DatasetError(f"{dataset_dir}/{split}: split has no shortest path lengths; choose splits that do")
    lengths = np.array([e.shortest_path_length for e in episodes])
    targets = np.array([e.object_type for e in episodes])
    return {t: lengths[targets == t] for t in TARGET_TYPES}


def run(args: argparse.Namespace) -> int:
    output_file(args.out, (".png", ".svg", ".pdf"), "--out")
    per_split = {s: split_lengths(args.dataset_dir, s) for s in args.splits}
    out = plot_lengths(per_split, args.out)
    for split, per_target in per_split.items():
        print(f"{split}: {sum(a.size for a in per_target.values())} episodes, "
              f"median shortest path {np.median(np.concatenate(list(per_target.values()))):.2f} m")
    print(f"wrote {out}")
    return 0
