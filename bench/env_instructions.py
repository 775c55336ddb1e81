"""ObjectNavEnv's per-step overhead over the raw controller in instructions, which this VM's noise
does not move (`bench/env_speed.py` measures it in seconds: two runs a minute apart gave -4% and
+89% on 2026-12-19).

Run: .venv/bin/python bench/env_instructions.py [--steps 600] [--size 64] [--reward explore-till-seen-count]
     [--vector-envs 32] [--vector-steps 40] [--resets 200]

Each side (the env, the raw controller; the loops of bench/env_speed.py, resets included: Stop
with p 1/6) runs in its own Python under valgrind's callgrind, instrumented only around its timed
loop (after two warm-up runs), by a helper built here with gcc from valgrind's `callgrind.h`.
Prints instructions per step of each side and the env's overhead. Each child runs with
PYTHONHASHSEED=0: with hashes random, two runs of one side differed by up to 0.3% (~2k a step);
with it fixed, three runs of the raw controller agreed within 0.1%. Instructions are not
seconds: the env's Python runs at a lower rate of instructions per cycle than the controller's
numba kernels, so its overhead in time is larger. Needs valgrind, gcc and valgrind's headers (Debian: valgrind).

Then the in-process vector env's own cost (`--vector-envs 0` skips it): N envs of the training
default's kind (8 procedural scenes) take the same uniform random actions (Stop 1/6) once through
`BatchedVectorEnv.step` and once stepped one by one (`vector.autoreset_step`), each from the same
saved states; the difference per env step is what batching the observations and infos costs.

Then episode resets (`--resets 0` skips them): an env's reset to a random episode of 8 procedural
scenes and a Stop, against the raw controller's share of that work (the scene opened when it
changes, the start teleport and its frame).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from env_speed import bench_env, loops  # bench/, the script's directory
from machine import describe  # bench/, likewise
from arg_types import nonnegative_int, positive_int  # bench/, the script's directory

HELPER = """#include <valgrind/callgrind.h>
void objnav_cg_start(void) { CALLGRIND_ZERO_STATS; CALLGRIND_START_INSTRUMENTATION; }
void objnav_cg_stop(void) { CALLGRIND_STOP_INSTRUMENTATION; CALLGRIND_DUMP_STATS; }
"""


def build_helper(folder: Path) -> Path:
    header = Path("/usr/include/valgrind/callgrind.h")
    if not shutil.which("valgrind") or not shutil.which("gcc") or not header.exists():
        sys.exit("env_instructions: needs valgrind, gcc and /usr/include/valgrind/callgrind.h "
                 "(Debian: apt install valgrind gcc)")
    src, lib = folder / "cg.c", folder / "libobjnav_cg.so"
    src.write_text(HELPER)
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
    return lib


def _instrumented(run, helper: str) -> None:
    """`run` twice to warm up (every scene built, every kernel loaded, every cache warm), then once
    counted (`run` starts from cold frame caches: bench/env_speed.py's loops)."""
    cg = ctypes.CDLL(helper)
    run()
    run()
    cg.objnav_cg_start()
    run()
    cg.objnav_cg_stop()


def child(side: str, steps: int, size: int, reward: str, helper: str) -> None:
    """One side, under callgrind: bench/env_speed.py's loops with resets (Stop with p 1/6)."""
    run_env, run_raw = loops(bench_env(size, reward), steps, 1 / 6, np.random.default_rng(0))
    _instrumented(run_env if side == "env" else run_raw, helper)


def vector_child(side: str, n: int, steps: int, size: int, reward: str, helper: str) -> None:
    """The vector env's steps, or the same envs' steps one by one, from the same saved states."""
    from objnav_data.env import EnvConfig
    from objnav_data.env.rewards import reward_config
    from objnav_data.env.vector import autoreset_step, make_vector_env

    cg = ctypes.CDLL(helper)
    venv = make_vector_env(EnvConfig(width=size, height=size, procedural_scenes=8, reward=reward_config(reward)), n)
    venv.reset(seed=list(range(n)))
    rng = np.random.default_rng(0)
    actions = [rng.integers(0, 6, n) for _ in range(steps)]

    def batched() -> None:
        for a in actions:
            venv.step(a)

    def one_by_one() -> None:
        for a in actions:
            for env, action in zip(venv.envs, a.tolist()):
                autoreset_step(env, action)

    run = batched if side == "vector" else one_by_one
    saved = venv.get_attr("state")
    for _ in range(2):  # every scene built and every path taken once, from these states
        batched()
        venv.set_attr("state", saved)
    venv.envs[0].controller.clear_frame_cache()  # the scenes' renderers, shared by the envs: both sides draw alike
    cg.objnav_cg_start()
    run()
    cg.objnav_cg_stop()


def reset_child(side: str, n: int, size: int, reward: str, helper: str) -> None:
    """`n` resets to random episodes of 8 procedural scenes, each ended by a Stop (the regime of a
    policy that stops at once, as the CPU default's 1M-step run does from ~150k steps on): the same
    loops, with every action a Stop, over the training default's scenes."""
    from objnav_data.env import make_env

    env = make_env(split="train", procedural_scenes=8, episodes_per_scene=24, width=size, height=size, reward=reward)
    run_env, run_raw = loops(env, n, 1.0, np.random.default_rng(0))
    _instrumented(run_env if side == "env-reset" else run_raw, helper)


def count(side: str, args, helper: Path, folder: Path) -> int:
    out = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no",
                          f"--callgrind-out-file={folder}/callgrind.{side}.%p",
                          sys.executable, __file__, "--child", side, "--steps", str(args.steps),
                          "--size", str(args.size), "--reward", args.reward, "--helper", str(helper),
                          "--vector-envs", str(args.vector_envs), "--vector-steps", str(args.vector_steps),
                          "--resets", str(args.resets)],
                         capture_output=True, text=True,
                         env={**os.environ, "PYTHONHASHSEED": "0"})  # every run's dict layouts: its counts
    found = re.search(r"Collected : (\d+)", out.stderr)
    if out.returncode != 0 or not found:
        sys.exit(f"env_instructions: the {side} side failed under valgrind:\n{out.stderr[-2000:]}")
    return int(found.group(1))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=positive_int, default=600)
    ap.add_argument("--size", type=positive_int, default=64)
    ap.add_argument("--reward", default="explore-till-seen-count")
    ap.add_argument("--vector-envs", type=positive_int, default=32)
    ap.add_argument("--vector-steps", type=positive_int, default=40)
    ap.add_argument("--resets", type=nonnegative_int, default=200,
                    help="episode resets (each with a Stop) to count; 0: none")
    ap.add_argument("--child", choices=("env", "raw", "vector", "one-by-one", "env-reset", "raw-reset"))
    ap.add_argument("--helper")
    args = ap.parse_args()
    if args.child in ("vector", "one-by-one"):
        vector_child(args.child, args.vector_envs, args.vector_steps, args.size, args.reward, args.helper)
        return
    if args.child in ("env-reset", "raw-reset"):
        reset_child(args.child, args.resets, args.size, args.reward, args.helper)
        return
    if args.child:
        child(args.child, args.steps, args.size, args.reward, args.helper)
        return
    print(describe(), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        helper = build_helper(folder)
        n = {side: count(side, args, helper, folder) for side in ("raw", "env")}
        per = {side: v / args.steps for side, v in n.items()}
        print(f"{args.steps} steps at {args.size}x{args.size}, reward {args.reward}, resets included: raw controller "
              f"{per['raw'] / 1e3:,.1f}k instructions a step, env {per['env'] / 1e3:,.1f}k; the env adds "
              f"{(per['env'] - per['raw']) / 1e3:,.1f}k ({100 * (n['env'] / n['raw'] - 1):.1f}%)", flush=True)
        if args.vector_envs:
            steps = args.vector_envs * args.vector_steps
            v = {side: count(side, args, helper, folder) / steps for side in ("one-by-one", "vector")}
            print(f"vector env, {args.vector_envs} envs x {args.vector_steps} steps (8 scenes, uniform random actions): "
                  f"stepped one by one {v['one-by-one'] / 1e3:,.1f}k instructions an env step, batched "
                  f"{v['vector'] / 1e3:,.1f}k; batching adds {(v['vector'] - v['one-by-one']) / 1e3:,.1f}k "
                  f"({100 * (v['vector'] / v['one-by-one'] - 1):.1f}%)", flush=True)
        if args.resets:
            r = {side: count(side, args, helper, folder) / args.resets for side in ("raw-reset", "env-reset")}
            raw, env = r["raw-reset"], r["env-reset"]
            print(f"{args.resets} resets to random episodes of 8 scenes, each with a Stop: raw controller "
                  f"{raw / 1e3:,.1f}k instructions a reset, env {env / 1e3:,.1f}k; the env adds "
                  f"{(env - raw) / 1e3:,.1f}k ({100 * (env / raw - 1):.1f}%)")


if __name__ == "__main__":
    main()
