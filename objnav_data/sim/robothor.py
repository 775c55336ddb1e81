"""RoboTHOR 2021 scenes, approximated from the challenge episodes themselves.

Geometry and looks are approximations, not RoboTHOR: the floor grid is rebuilt from the
dataset (every episode start lies on the 0.25 m grid; every shortest path runs through free
space, and a cell is free where a path passes within half a cell of its centre), everything
else is wall, and each target type is one object, as in RoboTHOR (the dataset names one target
object per scene and type): on the wall cell beside the floor nearest to all of its episodes' path
ends (the least largest distance; one object a cell), with those ends as its approach points,
where `GetShortestPath` to it ends (the real paths end where the object comes into view, 0.6 m
apart at the median). There is no furniture and no distractor, and objects take the embedded
catalogue's shapes. What this gives: the real challenge episodes (start pose, target,
shortest-path length for SPL) run offline, with floor outlines close to the real ones.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from objnav_data.dataset.episodes import load_file
from objnav_data.errors import DatasetError
from objnav_data.sim.catalogue import OBJECT_KINDS, make_object
from objnav_data.sim.scene import CEILING, Scene

CELL = 0.25
_PAD = 2  # wall cells around the free area
_SURFACE_HEIGHT = 0.7  # the block an object on a "surface" stands on


def scene_episodes(scene: str, dataset_dir: str | Path) -> list:
    """Every episode of `scene` with a shortest path, from any split of the dataset."""
    root = Path(dataset_dir)
    episodes = []
    for path in sorted(root.glob(f"*/episodes/{scene}.json.gz")):
        split = path.parent.parent.name
        episodes += [e for e in load_file(path, split) if e.shortest_path is not None]
    if not episodes:
        raise DatasetError(f"{root}: no episodes with shortest paths for scene {scene!r} "
                           "(test scenes carry none); use a train or val scene")
    return episodes


def _mark_path(free: np.ndarray, corners: np.ndarray, ox: float, oz: float) -> None:
    """Mark the cells whose centre a path passes within half a cell of.

    Shortest paths are taut: they hug the corners of furniture the dataset does not describe,
    so a cell the path only clips at a corner is mostly furniture; freeing it would open
    shortcuts. A path through a cell's inscribed circle frees it.
    """
    pts = [a + (b - a) * np.linspace(0.0, 1.0, max(2, int(np.hypot(*(b - a)) / 0.02) + 2))[:, None]
           for a, b in zip(corners[:-1], corners[1:])]
    if not pts:
        return
    pts = np.concatenate(pts)
    base = np.floor((pts - (ox, oz)) / CELL + 0.5).astype(int)  # columns (x), rows (z)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            j, i = base[:, 0] + dj, base[:, 1] + di
            near = np.hypot(ox + j * CELL - pts[:, 0], oz + i * CELL - pts[:, 1]) <= CELL / 2
            free[i[near], j[near]] = True


def approximate_scene(name: str, dataset_dir: str | Path) -> Scene:
    episodes = scene_episodes(name, dataset_dir)
    starts = np.array([(e.initial_position[0], e.initial_position[2]) for e in episodes])
    paths = [np.array([(c[0], c[2]) for c in e.shortest_path]) for e in episodes]
    every = np.concatenate([starts] + paths)
    ox = np.floor(every[:, 0].min() / CELL) * CELL - _PAD * CELL
    oz = np.floor(every[:, 1].min() / CELL) * CELL - _PAD * CELL
    nx = int(np.ceil((every[:, 0].max() - ox) / CELL)) + _PAD + 1
    nz = int(np.ceil((every[:, 1].max() - oz) / CELL)) + _PAD + 1
    free = np.zeros((nz, nx), bool)
    sc = np.floor((starts - (ox, oz)) / CELL + 0.5).astype(int)
    free[sc[:, 1], sc[:, 0]] = True
    for p in paths:
        _mark_path(free, p, ox, oz)
    # close one-cell holes: a blocked cell with free cells on both sides along both axes
    inner = free[1:-1, 1:-1]
    hole = ~inner & free[:-2, 1:-1] & free[2:, 1:-1] & free[1:-1, :-2] & free[1:-1, 2:]
    free[1:-1, 1:-1] |= hole
    _join_components(free)

    top = np.where(free, 0.0, CEILING + 0.1).astype(np.float32)
    room = np.where(free, 0, -1).astype(np.int32)
    material = np.zeros((nz, nx), np.int32)
    objects = []
    by_type: dict[str, list[np.ndarray]] = {}
    for e, p in zip(episodes, paths):
        by_type.setdefault(e.object_type, []).append(p[-1])
    blocked = _exposed_wall_cells(free)
    blocked_xz = np.stack([ox + blocked[:, 1] * CELL, oz + blocked[:, 0] * CELL], axis=1)
    taken = np.zeros(len(blocked), bool)
    for object_type in sorted(by_type):
        ends = np.unique(np.round(np.array(by_type[object_type]), 3), axis=0)
        kind = OBJECT_KINDS[object_type]
        worst = np.hypot(blocked_xz[:, None, 0] - ends[None, :, 0], blocked_xz[:, None, 1] - ends[None, :, 1]).max(1)
        k = int(np.argmin(np.where(taken, np.inf, worst)))  # the untaken wall cell whose farthest path end is nearest
        taken[k] = True
        i, j = blocked[k]
        x, z = blocked_xz[k]
        top[i, j] = base = 0.02 if kind.placement == "floor" else _SURFACE_HEIGHT  # a plinth or a surface block
        material[i, j] = 1
        obj = make_object(object_type, float(x), base, float(z), 0, len(objects))
        # its cell already blocks movement; a path to it ends at one of its episodes' ends
        objects.append(replace(obj, blocks_movement=False, approach=tuple(map(tuple, ends.tolist()))))
    palette = np.array([[(0.82, 0.8, 0.74), (0.75, 0.74, 0.7)], [(0.55, 0.4, 0.26), (0.66, 0.5, 0.34)]],
                       dtype=np.float32)
    return Scene(name=name, origin=(float(ox), float(oz)), cell=CELL, block_top=top, block_material=material,
                 room=room, palette=palette, floor_palette=np.array([(0.62, 0.58, 0.52)], np.float32),
                 objects=objects, family="robothor-approx", start_hint=(float(starts[0, 0]), float(starts[0, 1])))


def _exposed_wall_cells(free: np.ndarray) -> np.ndarray:
    """(n, 2) blocked cells with a free cell beside them (not diagonally): where an object stands
    in view of the floor. Objects used to take the nearest wall cell of any kind, which hid them
    behind their neighbours' full-height blocks or inside another type's block on the same cell:
    8.3% of the val episodes' targets and 10.3% of train's were out of view from every free cell
    (`objnav-data sim-check`), so no agent could succeed on them."""
    pad = np.pad(free, 1)
    beside = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
    return np.argwhere(~free & beside)


def _components(free: np.ndarray) -> list[np.ndarray]:
    """4-connected components of free cells, largest first, each as (n, 2) cells."""
    label = np.full(free.shape, -1)
    comps = []
    for start in map(tuple, np.argwhere(free)):
        if label[start] >= 0:
            continue
        label[start] = len(comps)
        stack, cells = [start], []
        while stack:
            i, j = stack.pop()
            cells.append((i, j))
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and label[a, b] < 0:
                    label[a, b] = len(comps)
                    stack.append((a, b))
        comps.append(np.array(cells))
    return sorted(comps, key=len, reverse=True)


def _join_components(free: np.ndarray) -> None:
    """Carve the shortest straight-and-turn corridor from each isolated piece to the main one.

    A start whose episode has a zero-length path (the target is already in view) can be the
    only known free cell around it; the real floor joins it to the rest.
    """
    comps = _components(free)
    main = comps[0]
    for comp in comps[1:]:
        d = np.abs(comp[:, None, :] - main[None, :, :]).sum(axis=2)
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        (i0, j0), (i1, j1) = comp[a], main[b]
        step_i = 1 if i1 >= i0 else -1
        step_j = 1 if j1 >= j0 else -1
        for i in range(i0, i1 + step_i, step_i):
            free[i, j0] = True
        for j in range(j0, j1 + step_j, step_j):
            free[i1, j] = True
        main = np.concatenate([main, comp])

