"""Shortest paths on the reachable grid: distance fields (Dijkstra) and path corners.

A distance field holds, for every reachable cell, the geodesic distance in metres to a goal:
a point (sources are the cells near it with a clear segment, at their straight-line distance)
or an object type (sources are the cells from which an object of that type can be seen; see
`EmbeddedController.goal_cells`). A position between cells is interpolated bilinearly between
the four cell centres around it (all reachable), else measured through the cell that holds it.
Paths descend the field, then are string-pulled into corners like AI2-THOR's NavMesh paths.
"""

from __future__ import annotations

import heapq
import math

import numba
import numpy as np

from objnav_data.sim.navigation import OFFSETS, Navigation

INF = np.inf


@numba.njit(cache=True)
def _dijkstra(dist: np.ndarray, edge_ok: np.ndarray, offsets: np.ndarray, edge_len: np.ndarray) -> None:
    nz, nx = dist.shape
    heap = [(0.0, 0)]
    heap.pop()
    for i in range(nz):
        for j in range(nx):
            if dist[i, j] < np.inf:
                heap.append((dist[i, j], i * nx + j))
    heapq.heapify(heap)
    while heap:
        d, c = heapq.heappop(heap)
        i, j = c // nx, c % nx
        if d > dist[i, j]:
            continue
        for k in range(offsets.shape[0]):
            if edge_ok[i, j, k]:
                a, b = i + offsets[k, 0], j + offsets[k, 1]
                nd = d + edge_len[k]
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    heapq.heappush(heap, (nd, a * nx + b))


def distance_field(nav: Navigation, sources: np.ndarray) -> np.ndarray:
    """Dijkstra from `sources` ((nz, nx) float, inf where not a source) over the 16-neighbour graph."""
    dist = np.where(nav.reachable, sources, INF).astype(np.float64)
    _dijkstra(dist, nav.edge_ok, OFFSETS, nav.edge_len)
    return dist


def point_sources(nav: Navigation, x: float, z: float, radius: float = 0.6) -> np.ndarray:
    """Cells within `radius` of (x, z) with a clear segment to it, at their distance to it."""
    s = nav.scene
    src = np.full(s.shape, INF)
    ci, cj = s.cell_of(x, z)
    r = int(np.ceil(radius / s.cell))
    for i in range(ci - r, ci + r + 1):
        for j in range(cj - r, cj + r + 1):
            if 0 <= i < s.shape[0] and 0 <= j < s.shape[1] and nav.reachable[i, j]:
                cx, cz = s.centre_of(i, j)
                d = float(np.hypot(cx - x, cz - z))
                if d <= radius and nav.segment_clear(cx, cz, x, z):
                    src[i, j] = d
    return src


def distance_at(nav: Navigation, field: np.ndarray, x: float, z: float) -> float:
    """Geodesic from a continuous position: bilinear between the four cell centres around it."""
    s = nav.scene
    nz, nx = s.shape
    # inside four reachable cell centres: bilinear interpolation of the field
    u, v = (x - s.origin[0]) / s.cell, (z - s.origin[1]) / s.cell
    j0, i0 = math.floor(u), math.floor(v)  # (every env step: Python floats, not numpy scalars)
    if 0 <= i0 < nz - 1 and 0 <= j0 < nx - 1:
        f00, f01 = field.item(i0, j0), field.item(i0, j0 + 1)
        f10, f11 = field.item(i0 + 1, j0), field.item(i0 + 1, j0 + 1)
        if f00 < INF and f01 < INF and f10 < INF and f11 < INF:
            a, b = u - j0, v - i0
            return float((f00 * (1 - a) + f01 * a) * (1 - b) + (f10 * (1 - a) + f11 * a) * b)
    i, j = s.cell_of(x, z)
    if 0 <= i < nz and 0 <= j < nx and field[i, j] < INF:
        cx, cz = s.centre_of(i, j)
        return float(field[i, j] + np.hypot(cx - x, cz - z))
    best = INF
    for a in range(i - 1, i + 2):
        for b in range(j - 1, j + 2):
            if 0 <= a < nz and 0 <= b < nx and field[a, b] < INF:
                cx, cz = s.centre_of(a, b)
                if nav.segment_clear(x, z, cx, cz):
                    best = min(best, float(field[a, b] + np.hypot(cx - x, cz - z)))
    return best


def path_corners(nav: Navigation, field: np.ndarray, sources: np.ndarray, x: float, z: float,
                 goal: tuple[float, float] | None = None) -> list[tuple[float, float]] | None:
    """Corners (x, z) of the shortest path from (x, z) down `field`; None if unreachable.

    Ends at the first source cell reached, then at `goal` if given (a point goal).
    """
    s = nav.scene
    nz, nx = s.shape
    i, j = s.cell_of(x, z)
    if not (0 <= i < nz and 0 <= j < nx) or field[i, j] == INF:
        best = None
        for a in range(i - 1, i + 2):
            for b in range(j - 1, j + 2):
                if 0 <= a < nz and 0 <= b < nx and field[a, b] < INF and nav.segment_clear(x, z, *s.centre_of(a, b)):
                    if best is None or field[a, b] < field[best]:
                        best = (a, b)
        if best is None:
            return None
        i, j = best
    points = [(x, z), s.centre_of(i, j)]
    while not (sources[i, j] < INF and field[i, j] >= sources[i, j] - 1e-9):  # until a source
        best_k, best_d = -1, INF
        for k in range(16):
            if nav.edge_ok[i, j, k]:
                a, b = i + OFFSETS[k, 0], j + OFFSETS[k, 1]
                d = nav.edge_len[k] + field[a, b]
                if d < best_d - 1e-12:
                    best_k, best_d = k, d
        if best_k < 0:  # pragma: no cover - a finite field always has a descent
            return None
        i, j = i + OFFSETS[best_k, 0], j + OFFSETS[best_k, 1]
        points.append(s.centre_of(i, j))
    if goal is not None:
        points.append(goal)
    return string_pull(nav, points)


def string_pull(nav: Navigation, points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Drop every point that the previous corner sees past (a clear segment to a later point)."""
    corners = [points[0]]
    anchor = 0
    while anchor < len(points) - 1:
        nxt = anchor + 1
        for k in range(len(points) - 1, anchor + 1, -1):
            if nav.segment_clear(*points[anchor], *points[k]):
                nxt = k
                break
        corners.append(points[nxt])
        anchor = nxt
    dedup = [corners[0]]
    for c in corners[1:]:
        if np.hypot(c[0] - dedup[-1][0], c[1] - dedup[-1][1]) > 1e-9:
            dedup.append(c)
    return dedup


def path_length(corners: list[tuple[float, float]]) -> float:
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    return float(np.hypot(*np.diff(c, axis=0).T).sum()) if len(c) > 1 else 0.0
