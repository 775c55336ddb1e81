"""Seeded procedural apartments: rooms joined by doorways, furniture, the 12 targets, distractors.

Scene names are `Procedural_Train{k}` and `Procedural_Val{k}` (k >= 1); the two families draw
from disjoint seeds, so no val apartment is a train apartment. The same name always gives the
same scene.
"""

from __future__ import annotations

import re
import zlib
from functools import lru_cache

import numba
import numpy as np

from objnav_data.errors import ObjnavError
from objnav_data.dataset.task import TARGET_TYPES
from objnav_data.sim.catalogue import DISTRACTOR_TYPES, FURNITURE, OBJECT_KINDS, make_object
from objnav_data.sim.navigation import build_navigation, footprint_cells
from objnav_data.sim.scene import CEILING, Scene, SceneObject

CELL = 0.25
_NAME = re.compile(r"^Procedural_(Train|Val)(\d+)$")
_WALL = 0  # material index of plain walls; rooms get their own wall materials after
_ROOM_TYPES = ("LivingRoom", "Kitchen", "Bedroom", "Office", "Bedroom", "Kitchen")
_ROOM_FURNITURE = {
    "LivingRoom": ("Sofa", "TVStand", "CoffeeTable", "Shelf", "SideTable"),
    "Kitchen": ("CounterTop", "DiningTable", "CounterTop", "SideTable"),
    "Bedroom": ("Bed", "Desk", "Dresser", "SideTable"),
    "Office": ("Desk", "Shelf", "SideTable", "Desk"),
}
_FURNITURE_SIZE = {  # (length along the wall, depth) in cells
    "Sofa": (8, 4), "TVStand": (5, 2), "CoffeeTable": (4, 2), "Shelf": (4, 2), "SideTable": (2, 2),
    "CounterTop": (9, 3), "DiningTable": (6, 4), "Bed": (6, 8), "Desk": (5, 3), "Dresser": (4, 2),
}
_WALL_COLOURS = np.array([
    (0.86, 0.82, 0.72), (0.72, 0.8, 0.86), (0.82, 0.74, 0.78), (0.76, 0.84, 0.72), (0.9, 0.86, 0.66),
    (0.7, 0.72, 0.82), (0.86, 0.76, 0.66), (0.8, 0.8, 0.8),
], dtype=np.float32)
_FLOOR_COLOURS = np.array([
    (0.55, 0.4, 0.26), (0.62, 0.6, 0.56), (0.45, 0.33, 0.22), (0.7, 0.66, 0.58), (0.5, 0.5, 0.55),
    (0.66, 0.5, 0.34), (0.4, 0.42, 0.46), (0.58, 0.46, 0.38),
], dtype=np.float32)


def parse_name(name: str) -> tuple[str, int]:
    m = _NAME.match(name)
    if not m or int(m.group(2)) < 1:
        raise ObjnavError(
            f"unknown procedural scene {name!r}; names are Procedural_Train<k> or Procedural_Val<k>, k >= 1"
        )
    return m.group(1).lower(), int(m.group(2))


def scene_names(split: str, n: int) -> list[str]:
    family = {"train": "Train", "val": "Val"}[split]
    return [f"Procedural_{family}{k}" for k in range(1, n + 1)]


def _split_rooms(rng: np.random.Generator, rect, walls: list, doors: list, depth: int) -> list:
    """Binary space partition of rect = (i0, j0, i1, j1) (inclusive interior cells)."""
    i0, j0, i1, j1 = rect
    h, w = i1 - i0 + 1, j1 - j0 + 1
    min_room = 10
    can_h, can_v = h >= 2 * min_room + 1, w >= 2 * min_room + 1
    if depth >= 3 or not (can_h or can_v) or (depth >= 2 and rng.random() < 0.35):
        return [rect]
    horizontal = can_h and (not can_v or (h > w if abs(h - w) > 4 else rng.random() < 0.5))
    if horizontal:
        cut = int(rng.integers(i0 + min_room, i1 - min_room + 1))
        walls.append(("h", cut, j0, j1))
        d = int(rng.integers(j0 + 1, j1 - 4))
        doors.append([(cut, j) for j in range(d, d + 4)])
        a, b = (i0, j0, cut - 1, j1), (cut + 1, j0, i1, j1)
    else:
        cut = int(rng.integers(j0 + min_room, j1 - min_room + 1))
        walls.append(("v", cut, i0, i1))
        d = int(rng.integers(i0 + 1, i1 - 4))
        doors.append([(i, cut) for i in range(d, d + 4)])
        a, b = (i0, j0, i1, cut - 1), (i0, cut + 1, i1, j1)
    return _split_rooms(rng, a, walls, doors, depth + 1) + _split_rooms(rng, b, walls, doors, depth + 1)


def _connected(free: np.ndarray) -> bool:
    """Every free cell reachable from the first one (4-connected)."""
    return _flood_connected(np.ascontiguousarray(free, dtype=np.bool_))


@numba.njit(cache=True)
def _flood_connected(free):
    nz, nx = free.shape
    total = 0
    start = -1
    for i in range(nz):
        for j in range(nx):
            if free[i, j]:
                total += 1
                if start < 0:
                    start = i * nx + j
    if total == 0:
        return False
    seen = np.zeros((nz, nx), np.bool_)
    stack = np.empty(total, np.int64)
    stack[0] = start
    seen[start // nx, start % nx] = True
    top, count = 1, 1
    while top > 0:
        top -= 1
        i, j = stack[top] // nx, stack[top] % nx
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < nz and 0 <= b < nx and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                count += 1
                stack[top] = a * nx + b
                top += 1
    return count == total


def _place_furniture(rng, top, material, room_rect, kind, mat_index, keep_free) -> tuple | None:
    """Put one piece against a random wall of the room; None if it does not fit."""
    i0, j0, i1, j1 = room_rect
    length, depth = _FURNITURE_SIZE[kind]
    for _ in range(20):
        side = int(rng.integers(4))
        if side in (0, 1):  # along a horizontal wall (top or bottom of the room)
            if j1 - j0 + 1 < length + 2:
                continue
            a = int(rng.integers(j0 + 1, j1 - length + 1))
            rect = (i0, a, i0 + depth - 1, a + length - 1) if side == 0 else (i1 - depth + 1, a, i1, a + length - 1)
        else:
            if i1 - i0 + 1 < length + 2:
                continue
            a = int(rng.integers(i0 + 1, i1 - length + 1))
            rect = (a, j0, a + length - 1, j0 + depth - 1) if side == 2 else (a, j1 - depth + 1, a + length - 1, j1)
        if kind in ("CoffeeTable", "DiningTable") and rng.random() < 0.7:  # free-standing, room centre
            ci, cj = (i0 + i1) // 2, (j0 + j1) // 2
            di, dj = (depth, length) if rng.random() < 0.5 else (length, depth)
            rect = (ci - di // 2, cj - dj // 2, ci - di // 2 + di - 1, cj - dj // 2 + dj - 1)
        ri0, rj0, ri1, rj1 = rect
        # one free cell of margin from what is already there, except the room's own walls
        area = top[max(ri0 - 1, i0):min(ri1 + 2, i1 + 1), max(rj0 - 1, j0):min(rj1 + 2, j1 + 1)]
        if (area > 0).any() or keep_free[ri0 - 1:ri1 + 2, rj0 - 1:rj1 + 2].any():
            continue
        trial = top.copy()
        trial[ri0:ri1 + 1, rj0:rj1 + 1] = FURNITURE[kind].height
        if not _connected(trial == 0):
            continue
        top[ri0:ri1 + 1, rj0:rj1 + 1] = FURNITURE[kind].height
        material[ri0:ri1 + 1, rj0:rj1 + 1] = mat_index
        return rect
    return None


@lru_cache(maxsize=128)
def generate_scene(name: str) -> Scene:
    """The apartment called `name` (see `parse_name`); deterministic, so made once per process
    (memoised: the scene is read-only to its users)."""
    family, k = parse_name(name)
    seed = zlib.crc32(f"objnav-procedural-{family}-{k}".encode())
    for attempt in range(50):
        scene = _try_generate(name, np.random.default_rng([seed, attempt]))
        if scene is not None:
            return scene
    raise RuntimeError(f"procedural generator found no valid layout for {name}")  # pragma: no cover


def _try_generate(name: str, rng: np.random.Generator) -> Scene | None:
    nx, nz = int(rng.integers(34, 50)), int(rng.integers(30, 44))
    top = np.full((nz, nx), CEILING + 0.1, dtype=np.float32)
    walls: list = []
    doors: list = []
    rooms = _split_rooms(rng, (1, 1, nz - 2, nx - 2), walls, doors, 0)
    if len(rooms) < 3:
        return None
    room_id = np.full((nz, nx), -1, dtype=np.int32)
    for r, (i0, j0, i1, j1) in enumerate(rooms):
        top[i0:i1 + 1, j0:j1 + 1] = 0.0
        room_id[i0:i1 + 1, j0:j1 + 1] = r
    keep_free = np.zeros((nz, nx), dtype=bool)
    for door in doors:
        for i, j in door:
            top[i, j] = 0.0
            keep_free[i - 2:i + 3, j - 2:j + 3] = True
    # walls: fill room ids of door cells from a neighbour so floors colour through
    for door in doors:
        for i, j in door:
            room_id[i, j] = max(room_id[i - 1, j], room_id[i, j - 1])
    if not _connected(top == 0):
        return None

    n_rooms = len(rooms)
    order = np.argsort([-(r[2] - r[0] + 1) * (r[3] - r[1] + 1) for r in rooms])
    room_types = [""] * n_rooms
    for rank, r in enumerate(order):
        room_types[r] = _ROOM_TYPES[rank % len(_ROOM_TYPES)]
    wall_cols = _WALL_COLOURS[rng.permutation(len(_WALL_COLOURS))[:n_rooms]]
    floor_cols = _FLOOR_COLOURS[rng.permutation(len(_FLOOR_COLOURS))[:n_rooms]]
    # palette: 0 outer walls, 1..n_rooms room walls, then one material per furniture kind
    furniture_names = list(FURNITURE)
    palette = [np.array([(0.78, 0.78, 0.76), (0.7, 0.7, 0.7)], dtype=np.float32)]
    palette += [np.stack([c, c * 0.9]) for c in wall_cols]
    palette += [np.array([FURNITURE[f].side, FURNITURE[f].top], dtype=np.float32) for f in furniture_names]
    material = np.zeros((nz, nx), dtype=np.int32)
    # interior wall cells take the colour of the room they face (the one above/left)
    for i in range(nz):
        for j in range(nx):
            if top[i, j] > 0:
                for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                    if 0 <= a < nz and 0 <= b < nx and room_id[a, b] >= 0:
                        material[i, j] = 1 + room_id[a, b]
                        break

    surfaces: list[tuple[str, tuple, int]] = []  # (kind, rect, room)
    for r, rect in enumerate(rooms):
        for kind in _ROOM_FURNITURE[room_types[r]]:
            if rng.random() < 0.85:
                placed = _place_furniture(rng, top, material, rect, kind,
                                          1 + n_rooms + furniture_names.index(kind), keep_free)
                if placed is not None and FURNITURE[kind].surface:
                    surfaces.append((kind, placed, r))

    objects: list[SceneObject] = []
    blocked = np.zeros((nz, nx), dtype=bool)  # cells floor objects take from the agent
    keep_door = np.zeros((nz, nx), dtype=bool)
    for door in doors:
        for i, j in door:
            keep_door[i - 1:i + 2, j - 1:j + 2] = True
    occupied: list[tuple[float, float, float]] = []  # (x, z, radius) of placed objects

    def world(i: float, j: float) -> tuple[float, float]:
        return (j * CELL, i * CELL)

    def free_spot(x: float, z: float, radius: float) -> bool:
        return all((x - a) ** 2 + (z - b) ** 2 >= (radius + c + 0.05) ** 2 for a, b, c in occupied)

    def place(object_type: str) -> bool:
        kind = OBJECT_KINDS[object_type]
        for _ in range(40):
            if kind.placement == "stand":
                stands = [s for s in surfaces if s[0] == "TVStand"] or [s for s in surfaces if s[0] == "Dresser"]
                if not stands:
                    kind_surface = [s for s in surfaces if s[0] in ("SideTable", "Desk")]
                    if not kind_surface:
                        return False
                    stands = kind_surface
                _, (i0, j0, i1, j1), _ = stands[int(rng.integers(len(stands)))]
                ci, cj = (i0 + i1) / 2, (j0 + j1) / 2
                x, z = world(ci, cj)
                base = float(top[int(round(ci)), int(round(cj))])
                facing = _facing_into_room(top, i0, j0, i1, j1)
            elif kind.placement == "surface":
                if not surfaces:
                    return False
                _, (i0, j0, i1, j1), _ = surfaces[int(rng.integers(len(surfaces)))]
                ci = rng.uniform(i0 - 0.3, i1 + 0.3)
                cj = rng.uniform(j0 - 0.3, j1 + 0.3)
                x, z = world(ci, cj)
                base = float(top[int(round(ci)), int(round(cj))])
                if base <= 0:
                    continue
                facing = int(rng.integers(4))
            else:  # floor, near a wall or furniture so it is out of the way
                r = int(rng.integers(n_rooms))
                i0, j0, i1, j1 = rooms[r]
                i, j = int(rng.integers(i0, i1 + 1)), int(rng.integers(j0, j1 + 1))
                if top[i, j] > 0 or keep_free[i, j]:
                    continue
                near = top[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2]
                if not (near > 0).any():
                    continue
                x, z = world(i, j)
                base = 0.0
                facing = int(rng.integers(4))
            if not free_spot(x, z, kind.radius):
                continue
            obj = make_object(object_type, x, base, z, facing, len(objects))
            if obj.blocks_movement:
                cells = footprint_cells(obj.parts, top.shape, (0.0, 0.0), CELL)
                trial = (top == 0) & ~blocked
                for c in cells:
                    trial[c] = False
                if not _connected(trial) or any(keep_door[c] for c in cells):
                    continue
                for c in cells:
                    blocked[c] = True
            objects.append(obj)
            occupied.append((x, z, kind.radius))
            if kind.placement == "floor":
                keep_free[scene_cell(z), scene_cell(x)] = True  # nothing else goes on this cell
            return True
        return False

    for target in TARGET_TYPES:
        if not place(target):
            return None
    for target in rng.choice(TARGET_TYPES, size=int(rng.integers(2, 6)), replace=True):
        place(str(target))
    for distractor in rng.choice(DISTRACTOR_TYPES, size=int(rng.integers(5, 10)), replace=True):
        place(str(distractor))

    walkable = (top == 0) & ~blocked
    if not _connected(walkable):
        return None
    start = np.argwhere(walkable)[len(np.argwhere(walkable)) // 2]
    scene = Scene(
        name=name,
        origin=(0.0, 0.0),
        cell=CELL,
        block_top=top,
        block_material=material,
        room=room_id,
        palette=np.stack(palette).astype(np.float32),
        floor_palette=floor_cols.astype(np.float32),
        objects=objects,
        family="procedural",
        start_hint=(float(start[1] * CELL), float(start[0] * CELL)),
    )
    if build_navigation(scene).n_grid != int(walkable.sum()):
        return None  # the exact collision raster disagrees with the cell-level plan: try again
    return scene


def scene_cell(v: float) -> int:
    return int(np.floor(v / CELL + 0.5))


def _facing_into_room(top: np.ndarray, i0: int, j0: int, i1: int, j1: int) -> int:
    """Which way a piece against a wall faces: towards the free side (0 +z, 1 +x, 2 -z, 3 -x)."""
    nz, nx = top.shape
    scores = {
        0: top[min(i1 + 1, nz - 1), j0:j1 + 1].mean() if i1 + 1 < nz else 9,
        2: top[max(i0 - 1, 0), j0:j1 + 1].mean() if i0 > 0 else 9,
        1: top[i0:i1 + 1, min(j1 + 1, nx - 1)].mean() if j1 + 1 < nx else 9,
        3: top[i0:i1 + 1, max(j0 - 1, 0)].mean() if j0 > 0 else 9,
    }
    return int(min(scores, key=scores.get))
