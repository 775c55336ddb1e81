"""Where the agent can be: collision raster, reachable grid positions, 16-neighbour graph.

The agent is a disk of radius `AGENT_RADIUS`. A fine raster (`FINE` m per pixel) marks every
point where the disk touches a block (wall, furniture) or an object that blocks movement;
a position is valid when its raster pixel is clear, and a move is valid when every point along
it (every `FINE` m) is. Reachable positions are the 0.25 m cell centres connected to the
scene's start by clear 4-neighbour moves, as AI2-THOR's `GetReachablePositions` walks them.
The planner graph joins each reachable cell to 16 neighbours (the 8 around it and the 8
knight moves) wherever the straight segment is clear; its shortest paths are within about 3%
of true any-angle lengths.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

from objnav_data.sim.scene import AGENT_RADIUS, BOX, Scene

FINE = 0.025
OFFSETS = np.array([(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1),
                    (1, 2), (2, 1), (-1, 2), (-2, 1), (1, -2), (2, -1), (-1, -2), (-2, -1)], dtype=np.int64)


@dataclass
class Navigation:
    scene: Scene
    clear: np.ndarray  # (FZ, FX) bool fine raster: the agent's centre may be here
    fine_origin: tuple[float, float]  # world (x, z) of fine pixel (0, 0)'s corner
    reachable: np.ndarray  # (nz, nx) bool cell centres reachable from the start
    edge_ok: np.ndarray  # (nz, nx, 16) bool
    edge_len: np.ndarray  # (16,) metres

    def valid(self, x: float, z: float) -> bool:
        u = int((x - self.fine_origin[0]) / FINE)
        v = int((z - self.fine_origin[1]) / FINE)
        return 0 <= v < self.clear.shape[0] and 0 <= u < self.clear.shape[1] and bool(self.clear[v, u])

    def segment_clear(self, x0: float, z0: float, x1: float, z1: float) -> bool:
        """Whether the agent's centre may travel the straight segment (sampled finer than the raster)."""
        return _segment_clear(self.clear, self.fine_origin[0], self.fine_origin[1], FINE, x0, z0, x1, z1)

    def points_clear(self, xs: np.ndarray, zs: np.ndarray) -> np.ndarray:
        u = np.floor((xs - self.fine_origin[0]) / FINE).astype(np.int64)
        v = np.floor((zs - self.fine_origin[1]) / FINE).astype(np.int64)
        inside = (u >= 0) & (v >= 0) & (u < self.clear.shape[1]) & (v < self.clear.shape[0])
        out = np.zeros(u.shape, dtype=bool)
        out[inside] = self.clear[v[inside], u[inside]]
        return out

    def reachable_positions(self) -> np.ndarray:
        """(n, 2) world (x, z) of reachable cell centres, row-major."""
        idx = np.argwhere(self.reachable)
        s = self.scene
        return np.stack([s.origin[0] + idx[:, 1] * s.cell, s.origin[1] + idx[:, 0] * s.cell], axis=1)

    @property
    def n_grid(self) -> int:
        return int(self.reachable.sum())


@numba.njit(cache=True)
def _segment_clear(clear, fx0, fz0, fine, x0, z0, x1, z1):
    n = max(2, int(math.hypot(x1 - x0, z1 - z0) / fine) + 2)
    for k in range(n):
        t = k / (n - 1)
        u = int(math.floor((x0 + (x1 - x0) * t - fx0) / fine))
        v = int(math.floor((z0 + (z1 - z0) * t - fz0) / fine))
        if u < 0 or v < 0 or v >= clear.shape[0] or u >= clear.shape[1] or not clear[v, u]:
            return False
    return True


def _obstacle_raster(scene: Scene, fz: int, fx: int, fine_origin) -> np.ndarray:
    xs = fine_origin[0] + (np.arange(fx) + 0.5) * FINE
    zs = fine_origin[1] + (np.arange(fz) + 0.5) * FINE
    j = np.floor((xs - scene.origin[0]) / scene.cell + 0.5).astype(np.int64)
    i = np.floor((zs - scene.origin[1]) / scene.cell + 0.5).astype(np.int64)
    nz, nx = scene.shape
    ii = np.clip(i, 0, nz - 1)[:, None]
    jj = np.clip(j, 0, nx - 1)[None, :]
    occupied = scene.block_top[ii, jj] > 0
    occupied |= ((i < 0) | (i >= nz))[:, None] | ((j < 0) | (j >= nx))[None, :]
    X, Z = np.meshgrid(xs, zs)
    for obj in scene.objects:
        if not obj.blocks_movement:
            continue
        for p in obj.parts:
            if p[0] == BOX:
                occupied |= (X >= p[1]) & (X <= p[2]) & (Z >= p[3]) & (Z <= p[4])
            else:
                occupied |= (X - p[1]) ** 2 + (Z - p[2]) ** 2 <= p[3] ** 2
    return occupied


def footprint_cells(parts: np.ndarray, shape: tuple[int, int], origin, cell: float) -> list[tuple[int, int]]:
    """Cells whose centre the agent cannot occupy because of these primitives' footprints."""
    out = []
    x0 = min(p[1] - (0 if p[0] == BOX else p[3]) for p in parts)
    x1 = max(p[2] if p[0] == BOX else p[1] + p[3] for p in parts)
    z0 = min(p[3] if p[0] == BOX else p[2] - p[3] for p in parts)
    z1 = max(p[4] if p[0] == BOX else p[2] + p[3] for p in parts)
    j0 = int(np.floor((x0 - AGENT_RADIUS - origin[0]) / cell))
    j1 = int(np.ceil((x1 + AGENT_RADIUS - origin[0]) / cell))
    i0 = int(np.floor((z0 - AGENT_RADIUS - origin[1]) / cell))
    i1 = int(np.ceil((z1 + AGENT_RADIUS - origin[1]) / cell))
    for i in range(max(i0, 0), min(i1, shape[0] - 1) + 1):
        for j in range(max(j0, 0), min(j1, shape[1] - 1) + 1):
            cx, cz = origin[0] + j * cell, origin[1] + i * cell
            for p in parts:
                if p[0] == BOX:
                    dx = max(p[1] - cx, 0.0, cx - p[2])
                    dz = max(p[3] - cz, 0.0, cz - p[4])
                    d = np.hypot(dx, dz)
                else:
                    d = np.hypot(cx - p[1], cz - p[2]) - p[3]
                if d <= AGENT_RADIUS + FINE:
                    out.append((i, j))
                    break
    return out


def _dilate(mask: np.ndarray, radius_px: int) -> np.ndarray:
    out = mask.copy()
    fz, fx = mask.shape
    for dv in range(-radius_px, radius_px + 1):
        for du in range(-radius_px, radius_px + 1):
            if dv * dv + du * du > radius_px * radius_px or (dv == 0 and du == 0):
                continue
            src = mask[max(0, -dv):fz - max(0, dv), max(0, -du):fx - max(0, du)]
            out[max(0, dv):fz - max(0, -dv), max(0, du):fx - max(0, -du)] |= src
    return out


def build_navigation(scene: Scene, start: tuple[float, float] | None = None) -> Navigation:
    """Collision raster, reachable cells from `start` (or the scene's hint) and planner edges."""
    x_min, x_max, z_min, z_max = scene.bounds()
    fine_origin = (x_min, z_min)
    fx = int(np.ceil((x_max - x_min) / FINE))
    fz = int(np.ceil((z_max - z_min) / FINE))
    occupied = _obstacle_raster(scene, fz, fx, fine_origin)
    clear = ~_dilate(occupied, int(np.ceil(AGENT_RADIUS / FINE)))
    nav = Navigation(scene, clear, fine_origin, np.zeros(scene.shape, bool), np.zeros(scene.shape + (16,), bool),
                     np.hypot(OFFSETS[:, 0], OFFSETS[:, 1]) * scene.cell)
    nz, nx = scene.shape
    ci, cj = np.mgrid[0:nz, 0:nx]
    cx = scene.origin[0] + cj * scene.cell
    cz = scene.origin[1] + ci * scene.cell
    centre_ok = nav.points_clear(cx, cz)
    # segments from every cell along each offset, sampled every FINE metres
    seg_ok = np.zeros((nz, nx, 16), bool)
    for k, (di, dj) in enumerate(OFFSETS):
        n = int(np.hypot(di, dj) * scene.cell / FINE) + 2
        ok = centre_ok.copy()
        for t in np.linspace(0.0, 1.0, n)[1:]:
            ok &= nav.points_clear(cx + dj * scene.cell * t, cz + di * scene.cell * t)
        seg_ok[:, :, k] = ok
    if start is None:
        start = scene.start_hint
    if start is None:
        raise ValueError(f"scene {scene.name} has no start position to grow reachability from")
    si, sj = scene.cell_of(*start)
    reachable = np.zeros((nz, nx), bool)
    if 0 <= si < nz and 0 <= sj < nx and centre_ok[si, sj]:
        reachable[si, sj] = True
        q = deque([(si, sj)])
        while q:
            i, j = q.popleft()
            for k in range(4):
                a, b = i + OFFSETS[k, 0], j + OFFSETS[k, 1]
                if 0 <= a < nz and 0 <= b < nx and not reachable[a, b] and seg_ok[i, j, k]:
                    reachable[a, b] = True
                    q.append((a, b))
    nav.reachable = reachable
    for k, (di, dj) in enumerate(OFFSETS):
        dest = np.zeros((nz, nx), bool)
        dest[max(0, -di):nz - max(0, di), max(0, -dj):nx - max(0, dj)] = \
            reachable[max(0, di):nz - max(0, -di), max(0, dj):nx - max(0, -dj)]
        seg_ok[:, :, k] &= reachable & dest
    nav.edge_ok = seg_ok
    return nav
