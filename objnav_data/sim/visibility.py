"""Object visibility as AI2-THOR defines it, independent of the frame size.

An object is visible when at least one of its visibility points (centre, top and four side
points of every primitive) is inside the camera frustum (horizontal and vertical field of
view, camera horizon included), within `visibilityDistance` of the agent's vertical axis
(AI2-THOR's proximity rule, measured over the floor), and the segment
from the camera to it crosses no block (wall, furniture) and no other object's primitive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from objnav_data.sim.rays import dda_start, ray_box, ray_circle
from objnav_data.sim.scene import BOX, Scene


def visibility_points(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 4): x, y, z, object index; first index of each object's points, n_obj + 1)."""
    pts, first = [], [0]
    for o in scene.objects:
        for p in o.parts:
            y0, y1 = p[5], p[6]
            ym = (y0 + y1) / 2
            if p[0] == BOX:
                cx, cz = (p[1] + p[2]) / 2, (p[3] + p[4]) / 2
                hx, hz = 0.45 * (p[2] - p[1]), 0.45 * (p[4] - p[3])
            else:
                cx, cz, hx, hz = p[1], p[2], 0.9 * p[3], 0.9 * p[3]
            idx = float(p[10])
            pts += [(cx, ym, cz, idx), (cx, y1 - 0.1 * (y1 - y0), cz, idx), (cx - hx, ym, cz, idx),
                    (cx + hx, ym, cz, idx), (cx, ym, cz - hz, idx), (cx, ym, cz + hz, idx)]
        first.append(len(pts))
    return np.array(pts, dtype=np.float64).reshape(-1, 4), np.array(first, dtype=np.int64)


@numba.njit(cache=True)
def _segment_blocked(cx, cy, cz, px, py, pz, obj, block_top, ox, oz, cell, prims) -> bool:
    """Does the segment camera -> point pass through a block or another object's primitive?"""
    dx, dz = px - cx, pz - cz
    length = math.hypot(dx, dz)
    end = 0.995
    nz, nx = block_top.shape
    if length > 1e-9:
        i, j, si, sj, tdx, tdz, tmx, tmz = dda_start(cx, cz, dx / length, dz / length, ox, oz, cell)
        t_in = 0.0
        t_end = length * end
        while t_in < t_end:
            t_out = min(tmx, tmz, t_end)
            if i < 0 or j < 0 or i >= nz or j >= nx:
                return True
            h = block_top[i, j]
            if h > 0:
                y_a = cy + (py - cy) * t_in / length
                y_b = cy + (py - cy) * t_out / length
                if min(y_a, y_b) < h:
                    return True
            if tmx < tmz:
                t_in = tmx
                tmx += tdx
                j += sj
            else:
                t_in = tmz
                tmz += tdz
                i += si
    for q in range(prims.shape[0]):
        if int(prims[q, 10]) == obj:
            continue
        if length > 1e-9:
            if prims[q, 0] == BOX:
                t0, t1, _ = ray_box(cx, cz, dx / length, dz / length, prims[q, 1], prims[q, 2], prims[q, 3], prims[q, 4])
            else:
                t0, t1 = ray_circle(cx, cz, dx / length, dz / length, prims[q, 1], prims[q, 2], prims[q, 3])
            t0, t1 = max(t0, 0.0), min(t1, length * end)
            if t0 > t1:
                continue
            y_a = cy + (py - cy) * t0 / length
            y_b = cy + (py - cy) * t1 / length
            if max(y_a, y_b) >= prims[q, 5] and min(y_a, y_b) <= prims[q, 6]:
                return True
        else:
            inside = (prims[q, 1] <= cx <= prims[q, 2] and prims[q, 3] <= cz <= prims[q, 4]) if prims[q, 0] == BOX \
                else (cx - prims[q, 1]) ** 2 + (cz - prims[q, 2]) ** 2 <= prims[q, 3] ** 2
            if inside and max(cy, py) >= prims[q, 5] and min(cy, py) <= prims[q, 6]:
                return True
    return False


@numba.njit(cache=True)
def visible_objects(cx, cy, cz, yaw, horizon, tan_h, tan_v, max_dist, points, first, centres,
                    block_top, ox, oz, cell, prims, out):
    """Fill `out` (n_obj bool) with each object's visibility from the camera pose."""
    sy, cyaw = math.sin(yaw), math.cos(yaw)
    sh, ch = math.sin(horizon), math.cos(horizon)
    for o in range(first.shape[0] - 1):
        out[o] = False
        ddx, ddz = centres[o, 0] - cx, centres[o, 2] - cz
        if ddx * ddx + ddz * ddz > (max_dist + 1.0) ** 2:
            continue
        for n in range(first[o], first[o + 1]):
            dx, dy, dz = points[n, 0] - cx, points[n, 1] - cy, points[n, 2] - cz
            if dx * dx + dz * dz > max_dist * max_dist:  # from the agent's vertical axis
                continue
            right = dx * cyaw - dz * sy
            fwd = dx * sy + dz * cyaw
            zc = fwd * ch - dy * sh
            yc = fwd * sh + dy * ch
            if zc <= 1e-6 or abs(right) > tan_h * zc or abs(yc) > tan_v * zc:
                continue
            if not _segment_blocked(cx, cy, cz, points[n, 0], points[n, 1], points[n, 2], o,
                                    block_top, ox, oz, cell, prims):
                out[o] = True
                break


@dataclass(frozen=True)
class SceneVisibility:
    """A scene's occluders and object sample points, with the camera's frustum, for visibility
    queries: `visible(x, y, z, yaw, pitch, reach, out)` fills `out` with each object's flag."""

    points: np.ndarray  # (n, 4) x, y, z, object index (`visibility_points`)
    first: np.ndarray  # first point of each object, n_obj + 1
    centres: np.ndarray  # (n_obj, 3)
    block_top: np.ndarray
    origin: tuple[float, float]
    cell: float
    primitives: np.ndarray
    tan_h: float  # tan of half the horizontal field of view
    tan_v: float  # tan of half the vertical field of view

    def visible(self, x: float, y: float, z: float, yaw: float, pitch: float, reach: float, out: np.ndarray) -> None:
        """Angles in radians; `reach` from the agent's vertical axis, in metres."""
        visible_objects(x, y, z, yaw, pitch, self.tan_h, self.tan_v, reach, self.points, self.first, self.centres,
                        self.block_top, self.origin[0], self.origin[1], self.cell, self.primitives, out)


def scene_visibility(scene: Scene, centres: np.ndarray, tan_h: float, tan_v: float) -> SceneVisibility:
    points, first = visibility_points(scene)
    return SceneVisibility(points, first, centres, scene.block_top, scene.origin, scene.cell, scene.primitives,
                           tan_h, tan_v)
