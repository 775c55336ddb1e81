"""`objnav-data repair DIR`: rewrite truncated episode files and rebuild the index."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from objnav_data.recording.reader import Recording
from objnav_data.recording.repair import repair


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("repair", help="rewrite truncated episode files as valid MCAP and rebuild the index")
    p.add_argument("directory", type=Path)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    Recording(args.directory)
    repaired, problems = repair(args.directory)
    for path in repaired:
        print(f"repaired {path}")
    for problem in problems:
        print(f"left alone: {problem}", file=sys.stderr)
    print(f"{len(repaired)} files repaired, index rebuilt ({len(problems)} unreadable files left alone)")
    return 0
