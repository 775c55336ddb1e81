"""`objnav-data index DIR`: rebuild index.parquet from the episode files (the files are the truth)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from objnav_data.progress import Progress
from objnav_data.recording.schema import write_index
from objnav_data.recording.lock import WriterLock
from objnav_data.recording.reader import Recording, index_with_copies


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("index", help="rebuild a recording's index.parquet from its MCAP files")
    p.add_argument("directory", type=Path)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    Recording(args.directory)  # checks it is a recording directory
    with WriterLock(args.directory, "objnav-data index", "its recorder rewrites the index itself as it goes "
                                                         "and when it finishes"):
        table, problems, copies = index_with_copies(args.directory, progress=Progress("indexing"))
        path = write_index(args.directory, table.to_pylist())
    for problem in problems:
        print(f"skipped: {problem}", file=sys.stderr)
    status = table.column("status").to_pylist()
    print(f"{path}: {table.num_rows} episodes ({status.count('truncated')} truncated, {status.count('gaps')} with "
          f"steps lost to damage, {len(problems) - len(copies)} unreadable files skipped"
          + (f", {len(copies)} copies of other files left out)" if copies else ")"))
    return 0
