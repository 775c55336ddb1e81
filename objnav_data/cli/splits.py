"""`objnav-data splits DATASET_DIR --split S`: difficulty thresholds and difficulty x target counts."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from objnav_data.dataset.difficulty import count_table, counts_as_table, target_counts, thresholds, assign
from objnav_data.dataset.episodes import load_split, split_files
from objnav_data.dataset.task import DIFFICULTIES, TARGET_TYPES
from objnav_data.errors import DatasetError
from objnav_data.output_paths import output_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("splits", help="path-length difficulty split of one dataset split")
    p.add_argument("dataset_dir", type=Path, help="directory holding SPLIT/episodes/*.json.gz")
    p.add_argument("--split", default="train", help="split to analyse (default: train)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.add_argument("--out", type=Path, help="also write the table as CSV and Parquet here")
    p.set_defaults(run=run)


ASSIGNMENT_SCHEMA = pa.schema([("episode_id", pa.string()), ("scene", pa.string()), ("object_type", pa.string()),
                               ("shortest_path_length", pa.float64()), ("difficulty", pa.string())])


def analyse(dataset_dir: Path, split: str) -> dict:
    """The report as a JSON-ready dict (thresholds and counts are None without path lengths)."""
    n_files = len(split_files(dataset_dir, split))
    episodes = load_split(dataset_dir, split)
    if not episodes:
        raise DatasetError(f"{dataset_dir}/{split}: no episodes (its {n_files} files hold empty lists); check the "
                           "dataset or choose another --split")
    targets = [e.object_type for e in episodes]
    report: dict = {"split": split, "episodes": len(episodes), "files": n_files,
                    "targets": target_counts(targets), "thresholds": None, "counts": None}
    difficulty = [None] * len(episodes)
    if all(e.shortest_path_length is not None for e in episodes):
        lengths = np.array([e.shortest_path_length for e in episodes])
        t = thresholds(lengths)
        report["thresholds"] = {"p20": t.p20, "p60": t.p60}
        codes = assign(lengths, t)
        report["counts"] = count_table(targets, codes)
        difficulty = [DIFFICULTIES[c] for c in codes]
    report["assignment"] = [{"episode_id": e.id, "scene": e.scene, "object_type": e.object_type,
                             "shortest_path_length": e.shortest_path_length, "difficulty": d}
                            for e, d in zip(episodes, difficulty)]  # per episode, for --out
    return report


def format_report(report: dict) -> str:
    lines = [f"split {report['split']}: {report['episodes']} episodes in {report['files']} scene files"]
    if report["counts"] is None:
        lines.append(f"split {report['split']} has no shortest path lengths: no difficulty split; "
                     "episodes per target type:")
        lines += [f"  {t:<12} {n:>7}" for t, n in report["targets"].items()]
        return "\n".join(lines)
    t = report["thresholds"]
    lines.append(f"thresholds (shortest_path_length, m): p20 = {t['p20']:.4f}  p60 = {t['p60']:.4f}  "
                 "(easy < p20 <= medium < p60 <= hard)")
    width = max(len(x) for x in TARGET_TYPES) + 1
    lines.append("target".ljust(width) + "".join(d.rjust(8) for d in DIFFICULTIES) + "total".rjust(8))
    for target in TARGET_TYPES:
        row = [report["counts"][d][target] for d in DIFFICULTIES]
        lines.append(target.ljust(width) + "".join(f"{n:>8}" for n in row) + f"{sum(row):>8}")
    totals = [sum(report["counts"][d].values()) for d in DIFFICULTIES]
    lines.append("total".ljust(width) + "".join(f"{n:>8}" for n in totals) + f"{sum(totals):>8}")
    return "\n".join(lines)


def write_tables(report: dict, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"splits_{report['split']}"
    if report["counts"] is None:
        rows = [{"target": t, "episodes": n} for t, n in report["targets"].items()]
        header = ["target", "episodes"]
        table = pa.Table.from_pylist(rows)
    else:
        table = counts_as_table(report["counts"])
        rows = table.to_pylist()
        header = table.column_names
    with open(stem.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)
    pq.write_table(table, stem.with_suffix(".parquet"))
    episodes = out / f"splits_{report['split']}_episodes.parquet"  # each episode's difficulty, to join or filter on
    pq.write_table(pa.Table.from_pylist(report["assignment"], schema=ASSIGNMENT_SCHEMA), episodes)
    return [stem.with_suffix(".csv"), stem.with_suffix(".parquet"), episodes]


def run(args: argparse.Namespace) -> int:
    if args.out:
        output_dir(args.out, "--out")
    report = analyse(args.dataset_dir, args.split)
    written = write_tables(report, args.out) if args.out else []
    if args.json:
        print(json.dumps({k: report[k] for k in ("split", "episodes", "thresholds", "counts", "targets")}))
    else:
        print(format_report(report))
        for path in written:
            print(f"wrote {path}")
    return 0
