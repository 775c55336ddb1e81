"""Scale-out: recording steps/s for 1, 2 and 4 workers on the local and the Ray backend.

Run: .venv/bin/python bench/ray_scale.py [--episodes 48] [--size 64] [--rounds 2]

The same recording (expert policy, procedural val scenes, `--size` frames, the same seed) made by
`record()` with `backend=local` (spawned processes) and `backend=ray` (actors of a Ray instance
started once on this machine, as `--ray-address` would join a cluster), rounds interleaved; prints
the median steps/s of each and the Ray backend's per-step overhead over local at the same worker
count (target: under 10% at 4 workers). Start-up (scene generation in every worker) is included,
as a user meets it. Prints, never asserts.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
from pathlib import Path

from objnav_data.env import EnvConfig
from objnav_data.recording.rollouts import RecordConfig, record
from arg_types import positive_int  # bench/, the script's directory


def one(backend: str, workers: int, episodes: int, size: int, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    cfg = RecordConfig(out=str(out), episodes=episodes, policy="expert", workers=workers, seed=5, backend=backend,
                       env=EnvConfig(split="val", order="sequential", width=size, height=size, procedural_scenes=4,
                                     max_steps=120))
    summary = record(cfg, progress=lambda *a: None)
    return summary["steps_per_second"]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=positive_int, default=48)
    p.add_argument("--size", type=positive_int, default=64)
    p.add_argument("--rounds", type=positive_int, default=2)
    a = p.parse_args()
    from objnav_data.ray_cluster import connect

    connect("")  # one local Ray instance for every Ray run (a cluster's would be joined the same way)
    tmp = Path(tempfile.mkdtemp(prefix="ray_scale_"))
    rates: dict[tuple[str, int], list[float]] = {}
    print(f"{os.cpu_count()} CPUs; {a.episodes} expert episodes at {a.size}x{a.size} per run, {a.rounds} rounds")
    for r in range(a.rounds):
        for workers in (1, 2, 4):
            for backend in (("local", "ray") if r % 2 == 0 else ("ray", "local")):
                rate = one(backend, workers, a.episodes, a.size, tmp / f"{backend}{workers}")
                rates.setdefault((backend, workers), []).append(rate)
                print(f"  round {r + 1}: {backend:<5} {workers} worker(s): {rate:8,.0f} steps/s", flush=True)
    print(f"\n{'workers':>7} {'local steps/s':>14} {'ray steps/s':>12} {'ray overhead':>13}")
    for workers in (1, 2, 4):
        lo, ra = (statistics.median(rates[(b, workers)]) for b in ("local", "ray"))
        print(f"{workers:>7} {lo:>14,.0f} {ra:>12,.0f} {100 * (lo / ra - 1):>+12.1f}%")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
