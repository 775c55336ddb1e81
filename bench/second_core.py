"""What work on the second core costs work on the first: is this machine's second core a free one?

Run: .venv/bin/python bench/second_core.py [--rounds 16] [--episodes 40] [--size 224]

Every way of taking work off the stepping thread (the recorder's writer thread and process, the
env stepping beside the policy, learning beside collecting) assumes the other core is free. On a
VM it may not be: its two vCPUs may be two hardware threads of one host core, or share its clock
and caches with other guests. This bench times the same env loop (a random policy's short
episodes, resets included; pinned to one core, where the system allows it) alone and with a
neighbour process busy on the other core (pinned there), in `--rounds` pairs. Each neighbour is
started once and stopped (SIGSTOP) for the loop's alone side and let go (SIGCONT) for the other,
so no start-up lands in a timing, and the sides' order alternates, so the machine's drift
cancels over the pairs. Prints each pair's slowdown and their median, for:
- `spin`: a pure-Python busy loop (no memory traffic: only the core itself is shared);
- `copy`: numpy copying 64 MB buffers (memory bandwidth and the shared cache);
- `zstd`: zstd level 1 and a CRC of 224x224 frames, as fast as it can (the recorder's child at
  full load);
- `zstd-paced`: the same with a 0.3 ms nap a frame (a child that keeps up, mostly idle).
On independent cores every figure would be ~0%. Prints, never asserts.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time

from arg_types import positive_int  # bench/, the script's directory
from machine import describe  # bench/, likewise
from record_speed import loop, timed  # bench/, likewise

FRAMES = """
import numpy as np, zlib, zstandard, time
rng = np.random.default_rng(0)
frames = [(rng.integers(0, 255, (224, 224, 3), np.uint8) // 32 * 32).tobytes() for _ in range(16)]
c = zstandard.ZstdCompressor(level=1)
i = 0
"""
NEIGHBOURS = {
    "spin": "while True: pass",
    "copy": "import numpy as np\na = np.ones(64 << 20, np.uint8); b = np.empty_like(a)\nwhile True: np.copyto(b, a)",
    "zstd": FRAMES + "while True:\n    b = frames[i % 16]; c.compress(b); zlib.crc32(b); i += 1",
    "zstd-paced": FRAMES + "while True:\n    b = frames[i % 16]; c.compress(b); zlib.crc32(b); i += 1\n"
                           "    time.sleep(0.0003)",
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=positive_int, default=16)
    ap.add_argument("--episodes", type=positive_int, default=40)
    ap.add_argument("--size", type=positive_int, default=224)
    args = ap.parse_args()
    print(describe(), flush=True)
    from objnav_data.env import make_env

    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=args.size, height=args.size,
                   order="sequential")
    steps = loop(env, args.episodes, "random")  # warm-up, and the step count
    pinned = hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) >= 2
    if pinned:  # this loop on one core, the neighbour on another: the scheduler moves neither
        first, second = sorted(os.sched_getaffinity(0))[:2]
        os.sched_setaffinity(0, {first})
    ratios: dict[str, list[float]] = {k: [] for k in NEIGHBOURS}
    alone: list[float] = []
    for name, code in NEIGHBOURS.items():
        pin = f"import os; os.sched_setaffinity(0, {{{second}}})\n" if pinned else ""
        neighbour = subprocess.Popen([sys.executable, "-c", pin + code])
        time.sleep(1.0)  # started and at work
        try:
            for r in range(args.rounds):  # the neighbour stopped and let go again: no start-up in a timing
                sides = ("alone", "with") if r % 2 == 0 else ("with", "alone")  # drift cancels over pairs
                t = {}
                for side in sides:
                    os.kill(neighbour.pid, signal.SIGSTOP if side == "alone" else signal.SIGCONT)
                    time.sleep(0.02)
                    t[side] = timed(lambda: loop(env, args.episodes, "random"))
                alone.append(t["alone"])
                ratios[name].append(t["with"] / t["alone"])
        finally:
            neighbour.kill()
            neighbour.wait()
        print(f"{name}: {args.rounds} pairs", flush=True)
    print(f"{args.size}x{args.size} random policy, {args.episodes} episodes ({steps} steps) a side"
          f"{', pinned to cores ' + str(first) + ' and ' + str(second) if pinned else ''}: alone "
          f"{statistics.median(alone) / steps * 1e6:.0f} us/step (median; {min(alone) / steps * 1e6:.0f}-"
          f"{max(alone) / steps * 1e6:.0f})")
    for name, v in ratios.items():
        each = ", ".join(f"{100 * (x - 1):+.0f}" for x in v)
        print(f"  with a {name:<10} neighbour: {100 * (statistics.median(v) - 1):+.1f}% (pairs: {each})")


if __name__ == "__main__":
    main()
