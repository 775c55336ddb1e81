"""Embedded simulator speed: steps/s for random actions, rendering and visibility included.

One process, one thread. Target: at least 2,000 steps/s at 224x224 RGB on one core.
Run: .venv/bin/python bench/sim_speed.py [--steps 5000] [--size 224] [--depth]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from objnav_data.sim import EmbeddedController
from objnav_data.sim.scene import AGENT_HEIGHT
from machine import describe  # bench/, the script's directory
from arg_types import positive_int  # bench/, the script's directory

ACTIONS = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "MoveAhead")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--size", type=positive_int, default=224)
    ap.add_argument("--depth", action="store_true")
    ap.add_argument("--scene", default="Procedural_Train1")
    args = ap.parse_args()
    print(describe(), flush=True)
    c = EmbeddedController(args.scene, width=args.size, height=args.size, renderDepthImage=args.depth)
    rng = np.random.default_rng(0)
    actions = [ACTIONS[i] for i in rng.integers(0, len(ACTIONS), args.steps)]
    for a in actions[:200]:  # warm-up: compiled kernels, camera tables for every horizon
        c.step(a).frame  # frames are drawn when read
    c.clear_frame_cache()  # the timed run's poses drawn anew, as a fresh process would (revisits within it cached)
    renderer = c._cur.renderer
    hits0, draws0 = renderer.hits, renderer.draws
    t0 = time.perf_counter()
    for a in actions:
        c.step(a).frame  # frames are drawn when read
    dt = time.perf_counter() - t0
    hits, draws = renderer.hits - hits0, renderer.draws - draws0
    # where the time goes, on the same poses
    cur = c._cur
    poses = []
    for a in actions[:1000]:
        c.step(a).frame  # frames are drawn when read
        poses.append((c.x, c.z, c.yaw, c.horizon))
    t1 = time.perf_counter()
    for x, z, yaw, h in poses:
        cur.renderer.draw(x, z, AGENT_HEIGHT, yaw, h)  # drawn afresh: these poses are in its cache
    t2 = time.perf_counter()
    out = np.zeros(len(cur.scene.objects), bool)
    for x, z, yaw, h in poses:  # what every event computes for its metadata
        cur.visibility.visible(x, AGENT_HEIGHT, z, math.radians(yaw), math.radians(h), c.visibility_distance, out)
    t3 = time.perf_counter()
    n = len(poses)
    step_ms = dt / args.steps * 1e3
    render_ms, vis_ms = (t2 - t1) / n * 1e3, (t3 - t2) / n * 1e3
    print(f"scene {args.scene}, {args.size}x{args.size} RGB{'+depth' if args.depth else ''}, "
          f"{args.steps} random actions, one process")
    print(f"steps/s: {args.steps / dt:,.0f}  ({step_ms:.3f} ms/step; target >= 2,000 steps/s); {draws:,} frames "
          f"drawn, {hits:,} from the renderer's cache")
    moved = np.mean([a != b for a, b in zip(poses[1:], poses[:-1])])
    # the controller's own work (actions, collision checks, metadata): the same steps with a stub renderer
    frame = np.zeros((args.size, args.size, 3), np.uint8)
    real = cur.renderer.render
    cur.renderer.render = lambda *a: (frame, None)
    t4 = time.perf_counter()
    for a in actions:
        c.step(a).frame  # frames are drawn when read
    rest_ms = (time.perf_counter() - t4) / args.steps * 1e3 - vis_ms
    cur.renderer.render = real
    print(f"  render {render_ms:.3f} ms per frame, on the {moved:.0%} of steps that changed the pose (a failed "
          f"action keeps the pose and its frame)  visibility {vis_ms:.3f} ms  "
          f"rest (actions, collisions, metadata) {rest_ms:.3f} ms")


if __name__ == "__main__":
    main()
