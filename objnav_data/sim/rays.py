"""Ray primitives of the 2.5D scene, shared by the renderer and the visibility test: where a ray
in the floor plane enters and leaves a box or an upright cylinder, and the start of a DDA walk
over the block grid."""

from __future__ import annotations

import math

import numba


@numba.njit(cache=True)
def ray_box(px, pz, dx, dz, x0, x1, z0, z1):
    """Entry/exit floor distances of a ray through an axis-aligned rectangle, and the entry face."""
    t0, t1, face = -1e30, 1e30, 0
    if abs(dx) < 1e-12:
        if px < x0 or px > x1:
            return 1e30, -1e30, 0
    else:
        a, b = (x0 - px) / dx, (x1 - px) / dx
        if a > b:
            a, b = b, a
        t0, t1 = a, b
    if abs(dz) < 1e-12:
        if pz < z0 or pz > z1:
            return 1e30, -1e30, 0
    else:
        a, b = (z0 - pz) / dz, (z1 - pz) / dz
        if a > b:
            a, b = b, a
        if a > t0:
            t0, face = a, 1
        t1 = min(t1, b)
    return t0, t1, face


@numba.njit(cache=True)
def ray_circle(px, pz, dx, dz, cx, cz, r):
    ox, oz = px - cx, pz - cz
    b = ox * dx + oz * dz
    c = ox * ox + oz * oz - r * r
    disc = b * b - c
    if disc < 0:
        return 1e30, -1e30
    s = math.sqrt(disc)
    return -b - s, -b + s


@numba.njit(cache=True, inline="always")
def dda_start(px, pz, dx, dz, ox, oz, cell):
    """Start of a 2D grid walk (DDA) from (px, pz) along the unit direction (dx, dz).

    Cell j spans [ox + (j - 0.5) cell, ox + (j + 0.5) cell]. Returns the cell (i, j), the steps
    (si, sj), the distance per cell along each axis and the distance to the first crossing.
    """
    u = (px - ox) / cell + 0.5
    v = (pz - oz) / cell + 0.5
    j, i = int(math.floor(u)), int(math.floor(v))
    sj = 1 if dx > 0 else -1
    si = 1 if dz > 0 else -1
    tdx = cell / abs(dx) if abs(dx) > 1e-12 else 1e30
    tdz = cell / abs(dz) if abs(dz) > 1e-12 else 1e30
    tmx = ((j + 1 - u) if dx > 0 else (u - j)) * tdx if abs(dx) > 1e-12 else 1e30
    tmz = ((i + 1 - v) if dz > 0 else (v - i)) * tdz if abs(dz) > 1e-12 else 1e30
    return i, j, si, sj, tdx, tdz, tmx, tmz
