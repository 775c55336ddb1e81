"""`objnav-data verify DIR`: each episode file's state (every CRC checked) and whether the index is current."""

from __future__ import annotations

import argparse
from pathlib import Path

from objnav_data.progress import Progress
from objnav_data.recording.lock import writer_of
from objnav_data.recording.reader import Recording
from objnav_data.recording.repair import OK_STATES, FileState, verify

STATES = ("complete", "repaired", "truncated", "damaged", "corrupt", "duplicate")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="check every episode file (CRCs, structure, summary) and the index; exit 0 "
                                      "only when all are intact and the index matches")
    p.add_argument("directory", type=Path)
    p.add_argument("--all", action="store_true", help="list every file, not only those that are not complete")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    Recording(args.directory)
    progress = Progress("verifying")

    def on_file(s: FileState, k: int, n: int) -> None:
        """Files not complete or left as .part (every file with --all) as they are found."""
        if args.all or s.state != "complete" or s.file.endswith(".part"):
            progress.end_line()
            print(f"{s.state:<9} {s.steps:>5} steps  {s.file}" + (f"  ({s.detail})" if s.detail else ""), flush=True)
        progress(k, n)

    writing = writer_of(args.directory)
    states, index_ok = verify(args.directory, on_file)
    for s in states:
        if s.state == "duplicate":  # found once every file was read
            print(f"{s.state:<9} {s.steps:>5} steps  {s.file}  ({s.detail})", flush=True)
    counts = {k: sum(1 for s in states if s.state == k) for k in STATES}
    print(f"{len(states)} files: " + ", ".join(f"{counts[k]} {k}" for k in STATES if k != "duplicate" or counts[k])
          + f"; index {'current' if index_ok else 'STALE'}")
    intact = all(s.state in OK_STATES for s in states) and not any(s.file.endswith(".part") for s in states)
    if writing:
        print(f"{writing} is writing this recording: its .part files are episodes in flight and the index "
              "is rewritten as it goes; verify again once it has finished")
    if counts["duplicate"]:
        print("remove one file of each copy named above (a copy is left out of the index and every read)")
    if not index_ok or any(s.state not in (*OK_STATES, "duplicate") or s.file.endswith(".part") for s in states):
        print("run `objnav-data repair " + str(args.directory) + "` to mend what can be mended")
    return 0 if intact and index_ok else 1
