"""Recorder figures: overhead over unrecorded rollouts, replay read speed, bytes per step, flatness.

Run: .venv/bin/python bench/record_speed.py [--episodes 20] [--flat 1000]
- overhead: wall time of N expert episodes at 224x224 recorded (raw frames) against the same
  episodes (same noise seeds) unrecorded (target: under 10% more);
- read: decoded steps/s (frames and scalars) from that recording, one core (target >= 10,000);
- bytes per step for raw, PNG and JPEG frames;
- flat: time to write an episode early and late in a long recording (episode 10 against 1,000).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from objnav_data.env import make_env
from objnav_data.env.policies import ExpertPolicy, RandomPolicy
from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from objnav_data.recording.reader import Recording


def rollouts(env, n: int, writer: RecordingWriter | None, policy_factory=ExpertPolicy) -> tuple[float, int, list]:
    steps, times = 0, []
    t0 = time.perf_counter()
    for k in range(n):
        policy = policy_factory()
        obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
        e0 = time.perf_counter()
        ep = writer.begin(info["episode_start"], obs, info["record"], policy="expert", seq=k) if writer else None
        done = False
        while not done:
            a = policy(env)
            obs, r, term, trunc, info = env.step(a)
            steps += 1
            if ep is not None:
                ep.step(a, obs, info["record"], info.get("episode_end"))
            done = term or trunc
        if writer:
            writer.finished(ep)
        times.append(time.perf_counter() - e0)
    return time.perf_counter() - t0, steps, times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--flat", type=int, default=1000)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="objnav-bench-"))
    try:
        env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=224, height=224,
                       order="sequential")
        rollouts(env, 2, None)  # warm-up
        plain_runs, recorded_runs = [], []
        for rep in range(3):  # alternate, best of three each: this machine's timings are noisy
            plain, steps, _ = rollouts(env, args.episodes, None)
            writer = RecordingWriter(tmp / f"raw{rep}", RecorderOptions("raw"))
            recorded, _, _ = rollouts(env, args.episodes, writer)
            writer.close()
            plain_runs.append(plain)
            recorded_runs.append(recorded)
        plain, recorded = min(plain_runs), min(recorded_runs)
        print(f"overhead: {args.episodes} expert episodes, {steps} steps at 224x224: unrecorded {plain:.2f} s, "
              f"recorded (raw) {recorded:.2f} s -> {100 * (recorded / plain - 1):+.1f}% (target < 10%; best of 3)")
        rec = Recording(tmp / "raw0")
        reads = []
        for _ in range(3):
            t0 = time.perf_counter()
            n = sum(len(ep.steps["step"]) for ep in rec.episodes())
            reads.append(time.perf_counter() - t0)
        dt = min(reads)
        print(f"read: {n} steps (frames + scalars) in {dt:.2f} s -> {n / dt:,.0f} steps/s (target >= 10,000; "
              "best of 3)")
        for codec in ("raw", "png", "jpeg"):
            w = RecordingWriter(tmp / codec if codec != "raw" else tmp / "raw2", RecorderOptions(codec))
            _, s, _ = rollouts(env, 5, w)
            w.close()
            print(f"bytes/step {codec:>4}: {w.bytes / s / 1e3:7.1f} kB  ({w.bytes / 1e6:.1f} MB for {s} steps)")
        small = make_env(split="val", procedural_scenes=1, episodes_per_scene=24, width=64, height=64,
                         max_steps=20, order="sequential")
        w = RecordingWriter(tmp / "flat", RecorderOptions("raw"), index_every=100)
        _, _, times = rollouts(small, args.flat, w, policy_factory=lambda: RandomPolicy(0))
        w.close()
        w_ = max(10, args.flat // 10)
        early, late = np.median(times[10:10 + w_]) * 1e3, np.median(times[-w_:]) * 1e3
        print(f"flat: {args.flat} short episodes (64x64, <= 20 steps): median episode time {early:.2f} ms over "
              f"episodes 10-{10 + w_}, {late:.2f} ms over the last {w_} ({100 * (late / early - 1):+.0f}%)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
