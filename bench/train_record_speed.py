"""What `objnav-train --record` costs: the CPU default config (configs/cnn-cpu.yaml) trained for
a few updates without recording and with each writer (`record_writer`: process, the default for
training; thread; inline), sides alternated over rounds, each with its collection and learner time.
Then `objnav-record`'s own loop (one env, a message an episode step) with the writer thread and
the writer process (what its `--writer auto` takes from 1,000 such episodes), on a long recording
of short 64x64 episodes.

Run: .venv/bin/python bench/train_record_speed.py [--steps 40960] [--rounds 2] [--writers process thread]
    [--record-episodes 2000]
Prints figures; asserts nothing. The CPU agent's episodes there are ~4.5 steps long at 64x64:
the regime where a file's fixed work, mostly Python, is most of a recorder's cost. (The writer
process starts a fresh interpreter, ~1.5 s, so it is for recordings that last longer than that.)
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from objnav_data.env import EnvConfig
from objnav_data.recording.rollouts import RecordConfig, record
from objnav_train.config import load_config
from objnav_train.run import train
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "cnn-cpu.yaml"


def run(steps: int, writer: str | None, tmp: Path, tag: str) -> dict:
    cfg = load_config(CONFIG)
    cfg = replace(cfg, steps=steps, out=str(tmp / f"run-{tag}"), val_every=0, checkpoint_every=10**6,
                  record=None if writer is None else str(tmp / f"rec-{tag}"), record_writer=writer or "process")
    os.sync()
    t0 = time.perf_counter()
    rows = train(cfg, log=lambda line: None)["rows"]
    wall = time.perf_counter() - t0
    recorded = sum(1 for _ in (tmp / f"rec-{tag}" / "episodes").glob("*.mcap")) if writer else 0
    shutil.rmtree(tmp / f"run-{tag}")
    shutil.rmtree(tmp / f"rec-{tag}", ignore_errors=True)
    return {"wall": wall, "collect": sum(r["time_collect_s"] for r in rows),
            "learn": sum(r["time_learn_s"] for r in rows), "episodes": recorded}


def recording(episodes: int, writer: str, tmp: Path, tag: str) -> float:
    cfg = RecordConfig(out=str(tmp / f"record-{tag}"), episodes=episodes, policy="random", writer=writer,
                       env=EnvConfig(split="val", order="sequential", width=64, height=64))
    os.sync()
    t0 = time.perf_counter()
    record(cfg)
    wall = time.perf_counter() - t0
    shutil.rmtree(tmp / f"record-{tag}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=positive_int, default=40960)
    ap.add_argument("--rounds", type=positive_int, default=2)
    ap.add_argument("--writers", nargs="+", default=["process", "thread"], choices=["process", "thread", "inline"])
    ap.add_argument("--record-episodes", type=positive_int, default=2000)
    args = ap.parse_args()
    print(describe(), flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="objnav-bench-"))
    sides: list[str | None] = [None, *args.writers]
    results: dict = {s: [] for s in sides}
    try:
        run(2048, None, tmp, "warm-up")  # scenes, compiled kernels, imports
        for r in range(args.rounds):
            for side in sides:
                results[side].append(run(args.steps, side, tmp, f"{side}-{r}"))
                x = results[side][-1]
                files = f", {x['episodes']} episode files" if side else ""
                print(f"  round {r + 1}, {side or 'no recording'}: {x['wall']:.1f} s (collection {x['collect']:.1f} s, "
                      f"learner {x['learn']:.1f} s){files}", flush=True)
        recorded: dict[str, list[float]] = {"thread": [], "process": []}
        for r in range(args.rounds):  # alternated, as above
            for w in recorded:
                recorded[w].append(recording(args.record_episodes, w, tmp, f"{w}-{r}"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    base = [x["wall"] for x in results[None]]
    print(f"objnav-train, configs/cnn-cpu.yaml, {args.steps} env steps, median of {args.rounds} rounds:")
    print(f"  no recording: {statistics.median(base):.1f} s")
    for side in args.writers:
        ratios = [x["wall"] / b for x, b in zip(results[side], base)]
        med = {k: statistics.median(x[k] for x in results[side]) for k in ("wall", "collect", "learn")}
        plain = {k: statistics.median(x[k] for x in results[None]) for k in ("collect", "learn")}
        print(f"  --record, writer {side}: {med['wall']:.1f} s, {100 * (statistics.median(ratios) - 1):+.0f}% "
              f"(collection {plain['collect']:.1f} -> {med['collect']:.1f} s, learner {plain['learn']:.1f} -> "
              f"{med['learn']:.1f} s)")
    print(f"objnav-record, {args.record_episodes} random-policy episodes at 64x64, raw frames, zstd, seconds "
          f"(rounds): " + "; ".join(f"writer {w} {statistics.median(t):.1f} ({', '.join(f'{x:.1f}' for x in t)})"
                                    for w, t in recorded.items()))


if __name__ == "__main__":
    main()

