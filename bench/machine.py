"""One line naming the machine a bench ran on, printed first: figures (and the learnt-weight
digests of tests/test_behaviour_digest.py) differ between kinds of CPU, and this VM has been
more than one kind (an AVX2-only AMD EPYC, and one of the Zen 4 kind with AVX-512)."""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path


def describe() -> str:
    """CPU model, family/model numbers, AVX-512 or not, cores; torch's CPU capability when torch is loaded."""
    info: dict[str, str] = {}
    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():  # the first processor's block is enough
            key, _, value = line.partition(":")
            key, value = key.strip(), value.strip()
            if key == "flags":
                flags = set(value.split())
                break
            if key in ("model name", "cpu family", "model"):
                info[key] = value
    except OSError:  # not Linux: what the platform module knows
        info["model name"] = platform.processor() or platform.machine()
    parts = [info.get("model name", "unknown CPU")]
    if "cpu family" in info:
        parts.append(f"family {info['cpu family']} model {info.get('model', '?')}")
    if flags:
        parts.append("AVX-512" + (" with bf16" if "avx512_bf16" in flags else "") if "avx512f" in flags
                     else "AVX2" if "avx2" in flags else "no AVX2")
    parts.append(f"{os.cpu_count()} cores")
    torch = sys.modules.get("torch")
    if torch is not None:
        parts.append(f"torch {torch.__version__} capability {torch.backends.cpu.get_cpu_capability()}")
    return "machine: " + ", ".join(parts)


if __name__ == "__main__":
    print(describe())
