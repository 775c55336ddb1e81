"""The CRC-32 of MCAP records: zlib's (the standard library's) against ISA-L's (`isal`, what the
recorder and the reader use: objnav_data/recording/crc.py), on what a recording CRCs.

Run: .venv/bin/python bench/crc_speed.py [--repeat 2000]

Prints, per buffer (a 224x224 and a 64x64 rendered frame, a 200-byte record): us per CRC and GB/s;
`crc32_combine` (the data section's CRC from a chunk's); and whether each CRC lets the GIL go
(two threads CRCing 8 MB buffers against one doing both: ~0.5x the time when it does).
"""

from __future__ import annotations

import argparse
import threading
import time
import zlib

from isal import isal_zlib

from objnav_data.env import make_env
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory

CRCS = {"zlib": zlib.crc32, "isal": isal_zlib.crc32}


def per_call(fn, buf, repeat: int) -> float:
    fn(buf)
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn(buf)
    return (time.perf_counter() - t0) / repeat


def threaded(fn, buf: bytes, n: int) -> float:
    """Two threads of `n` CRCs each, over the time of one thread doing all `2 n`."""
    t0 = time.perf_counter()
    for _ in range(2 * n):
        fn(buf)
    alone = time.perf_counter() - t0
    threads = [threading.Thread(target=lambda: [fn(buf) for _ in range(n)]) for _ in range(2)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return (time.perf_counter() - t0) / alone


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=positive_int, default=2000)
    args = ap.parse_args()
    print(describe(), flush=True)
    buffers = {}
    for size in (224, 64):
        env = make_env(split="val", procedural_scenes=1, episodes_per_scene=2, width=size, height=size)
        obs, _ = env.reset(seed=0)
        buffers[f"{size}x{size} frame"] = memoryview(obs["rgb"].copy()).cast("B")
        env.close()
    buffers["200-byte record"] = bytes(range(200))
    for name, buf in buffers.items():
        assert CRCS["isal"](buf) == CRCS["zlib"](buf)  # the same CRC, or the comparison means nothing
        line = []
        for lib, fn in CRCS.items():
            s = per_call(fn, buf, args.repeat * (20 if len(buf) < 1000 else 1))
            line.append(f"{lib} {s * 1e6:.2f} us ({len(buf) / s / 1e9:.1f} GB/s)")
        print(f"{name} ({len(buf):,} bytes): {', '.join(line)}")
    combine = per_call(lambda _: isal_zlib.crc32_combine(0x12345678, 0x9ABCDEF0, 150_528), None, 100 * args.repeat)
    print(f"isal crc32_combine: {combine * 1e6:.2f} us (a second pass over a 224x224 frame with isal: "
          f"{per_call(CRCS['isal'], buffers['224x224 frame'], args.repeat) * 1e6:.2f} us)")
    big = bytes(8 << 20)
    print("two threads CRCing 8 MB buffers, time against one thread doing both: "
          + ", ".join(f"{lib} {threaded(fn, big, 10):.2f}x" for lib, fn in CRCS.items()))


if __name__ == "__main__":
    main()
