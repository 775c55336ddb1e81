"""`objnav-data repair DIR`: mend cut and damaged episode files from their intact chunks, rebuild the index."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from objnav_data.recording.reader import Recording
from objnav_data.recording.repair import repair


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("repair", help="rewrite cut and damaged episode files from their intact chunks as valid "
                                      "MCAP, remove header-less .part files, rebuild the index; exit 1 when "
                                      "something could not be mended")
    p.add_argument("directory", type=Path)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    Recording(args.directory)
    report = repair(args.directory)
    for path, what in report.repaired:
        print(f"repaired {path}: {what}")
    for name, why in report.removed:
        print(f"removed {name}: {why}")
    for line in report.left:
        print(f"not mended: {line}", file=sys.stderr)
    print(f"{len(report.repaired)} files repaired, {len(report.removed)} removed (episodes lost), "
          f"{len(report.left)} not mended; index rebuilt")
    return 0 if report.ok else 1
