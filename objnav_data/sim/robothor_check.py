"""How well the approximate RoboTHOR scenes reproduce the dataset's shortest paths, two measures.

For every episode: is the start reachable; is the planner's geodesic from the start to the end of
the dataset's shortest path within a tolerance (15%) of `shortest_path_length` (the floor's fit:
`within`); and is the length of `GetShortestPath(objectType)` from the start, the call the dataset
was made with and clients such as AllenAct take as the optimum, within it (the object's fit:
`path_within`). Episodes with a zero-length path count when the start is the end (within a cell).
And can an agent succeed at all: is the target in view from some reachable cell (`in_view`)?
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from objnav_data.sim import planner
from objnav_data.sim.controller import EmbeddedController
from objnav_data.sim.robothor import scene_episodes


@dataclass(frozen=True)
class SceneCheck:
    scene: str
    episodes: int
    starts_reachable: int
    within: int  # start-to-path-end geodesic within tolerance of shortest_path_length
    median_ratio: float
    path_within: int  # GetShortestPath(objectType) length within tolerance of shortest_path_length
    path_median_ratio: float
    in_view: int  # episodes whose target can be seen from a reachable cell (the others cannot succeed)

    @property
    def fraction_within(self) -> float:
        return self.within / self.episodes

    @property
    def path_fraction_within(self) -> float:
        return self.path_within / self.episodes


def _fits(length: float, measured: float, tolerance: float) -> tuple[bool, float]:
    """(within tolerance, ratio): a zero-length path fits when the measure is at most one cell."""
    if length < 1e-6:
        good = measured <= 0.25
        return good, 1.0 if good else np.inf
    return abs(measured - length) <= tolerance * length, measured / length


def check_scene(scene_name: str, dataset_dir: str | Path, splits: tuple[str, ...] | None = None,
                tolerance: float = 0.15) -> SceneCheck:
    ctrl = EmbeddedController(scene_name, dataset_dir=dataset_dir, width=16, height=16)
    scene, nav = ctrl.scene, ctrl.navigation
    episodes = [e for e in scene_episodes(scene_name, dataset_dir) if splits is None or e.split in splits]
    reachable = within = path_within = in_view = 0
    ratios, path_ratios = [], []
    for e in episodes:
        sx, sz = e.initial_position[0], e.initial_position[2]
        i, j = scene.cell_of(sx, sz)
        ok = 0 <= i < scene.shape[0] and 0 <= j < scene.shape[1] and bool(nav.reachable[i, j])
        reachable += ok
        end = ("point", round(e.shortest_path[-1][0], 3), round(e.shortest_path[-1][2], 3))
        field, _ = ctrl.distance_field(end)  # cached per path end by the controller
        good, ratio = _fits(e.shortest_path_length, planner.distance_at(nav, field, sx, sz), tolerance)
        within += bool(good and ok)
        ratios.append(ratio)
        ev = ctrl.step("GetShortestPath", objectType=e.object_type, position={"x": sx, "y": 0.0, "z": sz})
        corners = ev.metadata["actionReturn"]["corners"] if ev.metadata["lastActionSuccess"] else None
        length = planner.path_length([(c["x"], c["z"]) for c in corners]) if corners else np.inf
        good, ratio = _fits(e.shortest_path_length, length, tolerance)
        path_within += bool(good and ok)
        path_ratios.append(ratio)
        in_view += ctrl.goal_in_view(("type", e.object_type))
    ctrl.stop()
    return SceneCheck(scene_name, len(episodes), reachable, within, float(np.median(ratios)), path_within,
                      float(np.median(path_ratios)), in_view)
