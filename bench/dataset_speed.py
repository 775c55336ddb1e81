"""How long loading the full train split and computing the difficulty table takes.

Target: under 3 s on one core. Run: .venv/bin/python bench/dataset_speed.py [DATASET_DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from objnav_data.dataset.difficulty import assign, count_table, thresholds
from objnav_data.dataset.episodes import default_dataset_dir, episodes_table, load_split
from objnav_data.errors import ObjnavError


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset_dir", nargs="?", type=Path, help="the RoboTHOR 2021 dataset (default: where "
                    "objnav-data finds it: $OBJNAV_ROBOTHOR_DIR, data/, ../shared)")
    root = ap.parse_args().dataset_dir or default_dataset_dir()
    if root is None:
        ap.error("no dataset: pass DATASET_DIR or fetch it with `objnav-data fetch robothor-2021`")
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        try:
            episodes = load_split(root, "train")
        except ObjnavError as exc:
            ap.error(str(exc))
        t1 = time.perf_counter()
        lengths = np.array([e.shortest_path_length for e in episodes])
        counts = count_table([e.object_type for e in episodes], assign(lengths, thresholds(lengths)))
        t2 = time.perf_counter()
        table = episodes_table(episodes)
        t3 = time.perf_counter()
        runs.append((t1 - t0, t2 - t1, t3 - t2))
    load, tab, arrow = np.min(np.array(runs), axis=0)
    total = sum(sum(v.values()) for v in counts.values())
    print(f"train split: {len(episodes)} episodes ({total} counted), {table.num_rows} table rows")
    print(f"load + validate: {load:.3f} s   difficulty table: {tab:.3f} s   "
          f"load + table: {load + tab:.3f} s (target < 3 s)   arrow table: {arrow:.3f} s   (best of 3)")


if __name__ == "__main__":
    main()
