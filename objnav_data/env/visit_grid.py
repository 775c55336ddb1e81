"""Episodic visit counts over the scene's reachable 0.25 m cells, on any backend.

Built from `GetReachablePositions` alone, so the embedded simulator and AI2-THOR give the same
grid. `cell_of` maps a continuous position to the nearest reachable cell. `observed` marks the
cells whose floor lies in the camera's view frustum with a clear line over reachable cells (the
area that ExploreTillSeen's `%explored` counts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class VisitGrid:
    positions: np.ndarray  # (n_grid, 2) world (x, z) of reachable cells
    origin: tuple[float, float]  # world (x, z) of index (0, 0)
    cell: float
    index: np.ndarray  # (nz, nx) int32: cell number, -1 where not reachable
    ij: np.ndarray  # (n_grid, 2) int64 row (z), column (x) of each cell

    @property
    def n_grid(self) -> int:
        return len(self.positions)

    @property
    def shape(self) -> tuple[int, int]:
        return self.index.shape

    def cell_of(self, x: float, z: float) -> int:
        """The reachable cell holding (x, z), else the nearest reachable one."""
        j = int(math.floor((x - self.origin[0]) / self.cell + 0.5))
        i = int(math.floor((z - self.origin[1]) / self.cell + 0.5))
        nz, nx = self.index.shape
        if 0 <= i < nz and 0 <= j < nx and (k := self.index.item(i, j)) >= 0:  # (every env step: no numpy scalars)
            return int(k)
        d = (self.positions[:, 0] - x) ** 2 + (self.positions[:, 1] - z) ** 2
        return int(np.argmin(d))

    def counts_image(self, counts: np.ndarray) -> np.ndarray:
        """Counts as an (nz, nx) array over the grid (0 where not reachable); row i is z."""
        img = np.zeros(self.index.shape, dtype=counts.dtype)
        img[self.ij[:, 0], self.ij[:, 1]] = counts
        return img

    def observed(self, x: float, z: float, yaw_deg: float, horizon_deg: float, hfov_deg: float,
                 vfov_deg: float, cam_y: float, max_range: float = 8.0) -> np.ndarray:
        """(n_grid,) bool: reachable cells whose floor is in view from this camera pose."""
        out = np.zeros(self.n_grid, bool)
        (_compiled or _compile())(self.positions, self.index, self.origin[0], self.origin[1], self.cell, x, z,
                                  math.radians(yaw_deg), horizon_deg, hfov_deg, vfov_deg, cam_y, max_range, out)
        return out


_compiled = None  # `_observed` compiled by numba on first use: the recorder's writer process and the data
# tools import this module for `VisitGrid` alone, and numba's import took ~0.11 s of their start


def _compile():
    global _compiled
    import numba

    _compiled = numba.njit(cache=True)(_observed)
    return _compiled


def _observed(positions, index, ox, oz, cell, x, z, yaw, horizon, hfov, vfov, cam_y, max_range, out):
    nz, nx = index.shape
    for k in range(positions.shape[0]):
        dx, dz = positions[k, 0] - x, positions[k, 1] - z
        dist = math.hypot(dx, dz)
        if dist > max_range:
            continue
        bearing = math.atan2(dx, dz) - yaw
        bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
        if abs(math.degrees(bearing)) > hfov / 2:
            continue
        depression = math.degrees(math.atan2(cam_y, max(dist, 1e-6)))  # angle below the horizontal
        if depression < horizon - vfov / 2 or depression > horizon + vfov / 2:
            continue
        n = int(math.ceil(dist / (cell / 2))) + 1  # a clear line over reachable cells, every half cell
        clear = True
        for s in range(n + 1):
            t = s / n
            j = int(math.floor((x + dx * t - ox) / cell + 0.5))
            i = int(math.floor((z + dz * t - oz) / cell + 0.5))
            if i < 0 or j < 0 or i >= nz or j >= nx or index[i, j] < 0:
                clear = False
                break
        out[k] = clear


def visit_grid(positions: np.ndarray, cell: float = 0.25) -> VisitGrid:
    """The grid of reachable positions `(n, 2)` (x, z), as `GetReachablePositions` returns them."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if len(positions) == 0:
        raise ValueError("the scene has no reachable positions")
    origin = (float(positions[:, 0].min()), float(positions[:, 1].min()))
    j = np.round((positions[:, 0] - origin[0]) / cell).astype(np.int64)
    i = np.round((positions[:, 1] - origin[1]) / cell).astype(np.int64)
    index = np.full((int(i.max()) + 1, int(j.max()) + 1), -1, dtype=np.int32)
    index[i, j] = np.arange(len(positions), dtype=np.int32)
    return VisitGrid(positions, origin, cell, index, np.stack([i, j], axis=1))


def visit_counts_per_step(cells: np.ndarray, cell_visits: np.ndarray, n_grid: int) -> np.ndarray:
    """(T + 1, n_grid) uint16 visit counts after each observation, from the env's own per-step
    (cell, visits of that cell) pairs: a cell's count only grows, so a running maximum carries it."""
    n = len(cells)
    counts = np.zeros((n, n_grid), np.uint16)
    counts[np.arange(n), np.asarray(cells, np.int64)] = cell_visits
    return np.maximum.accumulate(counts, axis=0) if n else counts
