"""What work on the second core costs work on the first: is this machine's second core a free one?

Run: .venv/bin/python bench/second_core.py [--rounds 7] [--episodes 60] [--size 224]

Every way of taking work off the stepping thread (the recorder's writer thread and process, the
env stepping beside the policy, learning beside collecting) assumes the other core is free. On a
VM it may not be: its two vCPUs may be two hardware threads of one host core, or share its clock
and caches with other guests. This bench times the same env loop (a random policy's short
episodes, resets included) alone and, right after, with a neighbour process busy on the other
core, in interleaved pairs, and prints the slowdown of each pair and their median for:
- `spin`: a pure-Python busy loop (no memory traffic: only the core itself is shared);
- `copy`: numpy copying 64 MB buffers (memory bandwidth and the shared cache);
- `zstd`: zstd level 1 and a CRC of 224x224 frames, as fast as it can (the recorder's child at
  full load);
- `zstd-paced`: the same with a 0.3 ms nap a frame (a child that keeps up, mostly idle).
On independent cores every figure would be ~0%. Prints, never asserts.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from machine import describe  # bench/, the script's directory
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
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--size", type=int, default=224)
    args = ap.parse_args()
    print(describe(), flush=True)
    from objnav_data.env import make_env

    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=args.size, height=args.size,
                   order="sequential")
    steps = loop(env, args.episodes, "random")  # warm-up, and the step count
    ratios: dict[str, list[float]] = {k: [] for k in NEIGHBOURS}
    alone: list[float] = []
    for r in range(args.rounds):
        for name, code in NEIGHBOURS.items():
            alone.append(timed(lambda: loop(env, args.episodes, "random")))
            neighbour = subprocess.Popen([sys.executable, "-c", code])
            time.sleep(0.5)  # started and at work
            try:
                ratios[name].append(timed(lambda: loop(env, args.episodes, "random")) / alone[-1])
            finally:
                neighbour.kill()
                neighbour.wait()
        print(f"round {r + 1}/{args.rounds}", flush=True)
    print(f"{args.size}x{args.size} random policy, {args.episodes} episodes ({steps} steps) a side: alone "
          f"{statistics.median(alone) / steps * 1e6:.0f} us/step (median; {min(alone) / steps * 1e6:.0f}-"
          f"{max(alone) / steps * 1e6:.0f})")
    for name, v in ratios.items():
        each = ", ".join(f"{100 * (x - 1):+.0f}" for x in v)
        print(f"  with a {name:<10} neighbour: {100 * (statistics.median(v) - 1):+.0f}% (pairs: {each})")


if __name__ == "__main__":
    main()
