"""Write ObjectNav episode datasets for procedural scenes in the RoboTHOR challenge format.

Same `SPLIT/episodes/SCENE.json.gz` layout and fields as the challenge, shortest paths from
the simulator's planner (to the nearest cell that sees the target: what success needs), so every
dataset tool (splits, lengths, the env) reads them as is.
Targets cycle through the 12 types; starts are reachable cells drawn uniformly, orientation a
multiple of 30 degrees, horizon 30 as in the challenge data.
"""

from __future__ import annotations

import gzip
import json
import os
import time
import zlib
from pathlib import Path
from typing import Callable

import numpy as np

from objnav_data.dataset.task import TARGET_TYPES
from objnav_data.sim.controller import EmbeddedController
from objnav_data.sim.planner import path_length
from objnav_data.sim.procedural import scene_names
from objnav_data.sim.scene import AGENT_HEIGHT


def scene_episodes(controller: EmbeddedController, n: int, seed: int) -> list[dict]:
    """`n` episodes in the controller's current scene."""
    scene = controller.scene
    rng = np.random.default_rng([seed, zlib.crc32(scene.name.encode())])
    cells = controller.navigation.reachable_positions()
    present = sorted({o.object_type for o in scene.objects if o.object_type in TARGET_TYPES},
                     key=TARGET_TYPES.index)
    offset = int(rng.integers(len(present)))
    counts = {t: 0 for t in present}
    episodes = []
    while len(episodes) < n:
        target = present[(len(episodes) + offset) % len(present)]
        x, z = cells[int(rng.integers(len(cells)))]
        # the path to where the target is first seen (the goal cells that success and the geodesic
        # reward use), not GetShortestPath's path to the object itself
        corners = controller.shortest_path(target, float(x), float(z))
        if corners is None:
            continue
        episodes.append({
            "id": f"{scene.name}_{target}_{counts[target]}",
            "scene": scene.name,
            "object_type": target,
            "initial_position": {"x": float(x), "y": AGENT_HEIGHT, "z": float(z)},
            "initial_orientation": int(rng.integers(12)) * 30,
            "initial_horizon": 30,
            "shortest_path": [{"x": float(cx), "y": 0.0, "z": float(cz)} for cx, cz in corners],
            "shortest_path_length": path_length(corners),
        })
        counts[target] += 1
    return episodes


def write_scene_file(path: Path, episodes: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with gzip.open(tmp, "wt") as f:
        json.dump(episodes, f)
    os.replace(tmp, path)


def generate_dataset(out: str | Path, scenes: int, episodes_per_scene: int, splits: tuple[str, ...] = ("train", "val"),
                     seed: int = 0, log: Callable[[str], None] = print) -> dict[str, int]:
    """Generate `scenes` scenes per split; returns episodes written per split."""
    out = Path(out)
    written = {}
    controller = None
    t0 = time.perf_counter()
    for split in splits:
        total = 0
        for k, name in enumerate(scene_names(split, scenes), 1):
            if controller is None:
                controller = EmbeddedController(name, width=32, height=32, agentType="deterministic")
            else:
                controller.reset(name)
            episodes = scene_episodes(controller, episodes_per_scene, seed)
            write_scene_file(out / split / "episodes" / f"{name}.json.gz", episodes)
            controller.stop()  # one scene at a time in memory
            total += len(episodes)
            log(f"[{split} {k}/{scenes}] {name}: {len(episodes)} episodes "
                f"({time.perf_counter() - t0:.1f} s)")
        written[split] = total
    return written
