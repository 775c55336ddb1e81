"""`objnav-view --save` on a 500-step episode at 224x224 (target: under 10 s).

Records one 500-step episode (random moves and turns, never Stop) to a temporary recording,
then times writing its .rrd. Run: .venv/bin/python bench/view_speed.py
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from objnav_data.env import make_env
from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from viewers.cli import save_rrd


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="objnav-view-bench-"))
    try:
        env = make_env(split="val", procedural_scenes=1, episodes_per_scene=12, width=224, height=224)
        writer = RecordingWriter(tmp / "rec", RecorderOptions("raw"))
        rng = np.random.default_rng(0)
        obs, info = env.reset(seed=0)
        ep = writer.begin(info["episode_start"], obs, info["record"], "random-no-stop")
        done = False
        while not done:
            a = int(rng.integers(5))
            obs, r, term, trunc, info = env.step(a)
            done = ep.step(a, obs, info["record"], info.get("episode_end"))
        writer.finished(ep)
        writer.close()
        files = sorted((tmp / "rec" / "episodes").glob("*.mcap"))
        t0 = time.perf_counter()
        save_rrd(files, tmp / "ep.rrd")
        dt = time.perf_counter() - t0
        print(f"objnav-view --save: {info['episode_length']}-step episode at 224x224 -> "
              f"{(tmp / 'ep.rrd').stat().st_size / 1e6:.1f} MB .rrd in {dt:.2f} s (target < 10 s)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
