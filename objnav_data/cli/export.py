"""`objnav-data export DIR --to minari OUT`: a recording in another library's dataset format."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from objnav_data.progress import Progress
from objnav_data.output_paths import output_dir, outside_recording
from objnav_data.recording.minari_export import export_minari


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a recording's complete episodes as a Minari dataset")
    p.add_argument("directory", type=Path)
    p.add_argument("--to", choices=["minari"], required=True, help="the format (minari)")
    p.add_argument("out", type=Path, help="the datasets root (Minari's MINARI_DATASETS_PATH)")
    p.add_argument("--dataset-id", default="objnav/embedded/recording-v0",
                   help="Minari dataset id, namespace/env/name-vN (default objnav/embedded/recording-v0)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    output_dir(args.out, "OUT")
    outside_recording(args.out, args.directory, "OUT")
    progress = Progress("exporting", "episodes")
    r = export_minari(args.directory, args.out, args.dataset_id, progress)
    progress.end_line()
    for problem in r["problems"]:
        print(f"skipped: {problem}", file=sys.stderr)
    print(f"{r['path']}: {r['episodes']} episodes ({r['skipped']} not exported: truncated, damaged or empty); "
          f"load with MINARI_DATASETS_PATH={args.out} minari.load_dataset({args.dataset_id!r})")
    return 0
