"""How well the approximate RoboTHOR scenes reproduce the dataset's shortest paths.

For every episode: is the start reachable, and is the planner's geodesic from the start to the
end of the dataset's shortest path within a tolerance (15%) of `shortest_path_length`?
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from objnav_data.sim import planner
from objnav_data.sim.navigation import build_navigation
from objnav_data.sim.robothor import approximate_scene, scene_episodes


@dataclass(frozen=True)
class SceneCheck:
    scene: str
    episodes: int
    starts_reachable: int
    within: int  # geodesic within tolerance of shortest_path_length
    median_ratio: float

    @property
    def fraction_within(self) -> float:
        return self.within / self.episodes


def check_scene(scene_name: str, dataset_dir: str | Path, splits: tuple[str, ...] | None = None,
                tolerance: float = 0.15) -> SceneCheck:
    scene = approximate_scene(scene_name, dataset_dir)
    nav = build_navigation(scene)
    episodes = [e for e in scene_episodes(scene_name, dataset_dir) if splits is None or e.split in splits]
    fields: dict[tuple[float, float], np.ndarray] = {}
    reachable = within = 0
    ratios = []
    for e in episodes:
        sx, sz = e.initial_position[0], e.initial_position[2]
        i, j = scene.cell_of(sx, sz)
        ok = 0 <= i < scene.shape[0] and 0 <= j < scene.shape[1] and bool(nav.reachable[i, j])
        reachable += ok
        end = (round(e.shortest_path[-1][0], 3), round(e.shortest_path[-1][2], 3))
        if end not in fields:
            fields[end] = planner.distance_field(nav, planner.point_sources(nav, *end))
        g = planner.distance_at(nav, fields[end], sx, sz)
        length = e.shortest_path_length
        if length < 1e-6:
            good = g <= 0.25  # a zero-length path: the start must be the end cell
            ratios.append(1.0 if good else np.inf)
        else:
            good = abs(g - length) <= tolerance * length
            ratios.append(g / length)
        within += bool(good and ok)
    return SceneCheck(scene_name, len(episodes), reachable, within, float(np.median(ratios)))
