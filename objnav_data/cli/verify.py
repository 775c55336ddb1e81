"""`objnav-data verify DIR`: each episode file's state and whether the index is current."""

from __future__ import annotations

import argparse
from pathlib import Path

from objnav_data.recording.reader import Recording
from objnav_data.recording.repair import verify


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="report every episode file's state (complete, truncated, corrupt)")
    p.add_argument("directory", type=Path)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    Recording(args.directory)
    states, index_ok = verify(args.directory)
    for s in states:
        print(f"{s.state:<9} {s.steps:>5} steps  {s.file}" + (f"  ({s.detail})" if s.detail else ""))
    counts = {k: sum(1 for s in states if s.state == k) for k in ("complete", "truncated", "corrupt")}
    print(f"{len(states)} files: {counts['complete']} complete, {counts['truncated']} truncated, "
          f"{counts['corrupt']} corrupt; index {'current' if index_ok else 'STALE: run objnav-data repair or index'}")
    return 0 if index_ok and not counts["corrupt"] and not any(s.file.endswith(".part") for s in states) else 1
