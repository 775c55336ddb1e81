"""`objnav-data steps DIR --out steps.parquet`: every step's scalars (no frames) as one table."""

from __future__ import annotations

import argparse
from pathlib import Path

import pyarrow as pa

from objnav_data.dataset.episodes import save_parquet
from objnav_data.recording.reader import STEP_FIELDS, Recording


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("steps", help="all step scalars of a recording as one Parquet table")
    p.add_argument("directory", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(run=run)


def steps_table(recording: Recording) -> pa.Table:
    parts = []
    for ep in recording.episodes(frames=False):
        n = len(ep.steps["step"])
        columns = {"record_id": pa.array([ep.record_id] * n), "episode_id": pa.array([ep.metadata["episode_id"]] * n),
                   "scene": pa.array([ep.metadata["scene"]] * n), "target": pa.array([ep.metadata["target"]] * n)}
        columns.update({name: pa.array(ep.steps[name]) for name in (*STEP_FIELDS, "log_time_ns")})
        if ep.action_probs is not None:  # per action step; the final observation has none
            probs = [row.tolist() for row in ep.action_probs] + [None] * (n - len(ep.action_probs))
            columns["action_probs"] = pa.array(probs, pa.list_(pa.float32()))
        parts.append(pa.table(columns))
    if not parts:
        return pa.table({"record_id": pa.array([], pa.string())})
    return pa.concat_tables(parts, promote_options="default")


def run(args: argparse.Namespace) -> int:
    table = steps_table(Recording(args.directory))
    save_parquet(table, args.out)
    episodes = len(set(table.column("record_id").to_pylist()))
    print(f"{args.out}: {table.num_rows} steps of {episodes} episodes, {table.num_columns} columns")
    return 0
