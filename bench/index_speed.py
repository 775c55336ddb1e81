"""What a recording's index costs the writer as its episodes grow (`RecordingWriter.finished`:
the row, and the periodic `index.parquet` rewrite), without episode files, so only the index is
timed. The rewrite must stay O(1) an episode: a long training recording (`objnav-train --record`,
a 1M-step run of 2-step episodes) has ~500,000 episodes.

Run: .venv/bin/python bench/index_speed.py [--episodes 100000]
Prints the time per episode so far and the process's resident memory at a few counts (what the
writer holds per episode: rows are kept as Python only until the index has them); asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from arg_types import positive_int  # bench/, the script's directory


class Finished:
    """What `RecordingWriter.finished` reads of an episode."""

    def __init__(self, k: int) -> None:
        self.k, self.bytes = k, 20_000

    def index_row(self) -> dict:
        return {"record_id": f"{self.k:06d}_Procedural_Train3_12", "episode_id": "Procedural_Train3_12",
                "scene": "Procedural_Train3", "target": "Mug", "split": "train", "difficulty": "easy", "policy": "ppo",
                "backend": "embedded", "steps": 2 + self.k % 5, "success": self.k % 9 == 0, "spl": 0.1,
                "path_length": 0.5, "shortest_path_length": 1.25, "return_total": -0.02, "ended_by": "stop",
                "status": "complete", "file": f"episodes/{self.k:06d}_Procedural_Train3_12.mcap", "bytes": None}


def rss_mb() -> float:
    """The process's resident memory now (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=positive_int, default=100_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        w = RecordingWriter(Path(tmp) / "r", RecorderOptions(writer="inline"))
        marks = {n for n in (1_000, 10_000, 100_000, 1_000_000) if n <= args.episodes} | {args.episodes}
        m0 = rss_mb()
        t0 = time.perf_counter()
        for k in range(1, args.episodes + 1):
            w.finished(Finished(k))
            if k in marks:
                s = time.perf_counter() - t0
                print(f"{k:>9,} episodes: {s:6.1f} s in finished(), {1e6 * s / k:5.0f} us an episode so far, "
                      f"resident memory +{rss_mb() - m0:,.0f} MB")
        t1 = time.perf_counter()
        w.close()
        print(f"final index of {args.episodes:,} rows: {time.perf_counter() - t1:.2f} s")


if __name__ == "__main__":
    main()
