"""`objnav-data steps DIR --out steps.parquet`: every step's scalars (no frames) as one table."""

from __future__ import annotations

import argparse
from pathlib import Path

from objnav_data.progress import Progress
from objnav_data.dataset.episodes import save_parquet
from objnav_data.output_paths import output_file, outside_recording
from objnav_data.recording.reader import Recording
from objnav_data.recording.steps_table import steps_table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("steps", help="all step scalars of a recording as one Parquet table")
    p.add_argument("directory", type=Path, help="a recording directory")
    p.add_argument("--out", type=Path, required=True, help="the Parquet file to write (.parquet)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    output_file(args.out, (".parquet",), "--out")
    outside_recording(args.out, args.directory, "--out")
    progress = Progress("reading", "episodes")
    table = steps_table(Recording(args.directory), progress)
    progress.end_line()  # damaged files skipped: the count may stop short
    save_parquet(table, args.out)
    episodes = len(set(table.column("record_id").to_pylist()))
    print(f"{args.out}: {table.num_rows} steps of {episodes} episodes, {table.num_columns} columns")
    return 0
