"""First-person RGB and depth by ray casting the 2.5D scene.

Every pixel's ray is split into a horizontal direction (azimuth) and a slope (rise per metre
travelled over the floor). Rays sharing an azimuth bin (one pixel wide at the image centre) share
one 2D walk through the grid, which lists what they pass (blocks and object primitives, as
intervals of floor distance, with the colours of their sides and caps); each pixel then finds the
first interval its own height crosses, or the floor or ceiling. This is exact for any camera
pitch up to the azimuth bin (at most half a pixel sideways), and costs one 2D walk per bin plus a
few tests per pixel. Primitives are tested only on the bins their bounding circle covers. Both
kernels are numba-compiled (`cache=True`, so a process pays compilation once per machine).
"""

from __future__ import annotations

import math
import struct
from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np

from objnav_data.sim.rays import dda_start, ray_box, ray_circle
from objnav_data.sim.scene import BOX, Scene

MAX_EVENTS = 48
TEX_PER_M = 40.0  # floor texture pixels per metre
MAX_DIST = 40.0
# Each renderer keeps its most recently drawn frames up to this many bytes (4 MB: ~340 frames at
# 64x64 RGB, ~27 at 224x224; 300 MB for a process on all 75 RoboTHOR scenes), so a pose drawn again
# (an episode's start, a look up and back down, the same start in another env of the process) is
# not drawn twice. `bench/frame_cache.py`, 32 envs on 8 scenes at 64x64: 35% of frames from the
# cache and 1.21x the env steps/s for a random policy, 64% and 1.37x when half the actions are Stop
# (a training run whose episodes are ~2 steps); 8 MB found 37% and 66%, 1,024 frames a scene all
# the hits there are, 256 most of them.
FRAME_CACHE_BYTES = 4 << 20
_POSE = struct.Struct("5d")  # a pose's exact bits as the cache's key: -0.0 is not 0.0 there


@dataclass(frozen=True)
class CameraTable:
    """Per-pixel ray tables for one frame size, field of view and camera horizon."""

    width: int
    height: int
    vfov: float  # degrees
    horizon: float  # degrees, positive looks down
    bin_of_pixel: np.ndarray  # (H*W,) int32 index into ray_offsets
    slope: np.ndarray  # (H*W,) float64 rise per metre over the floor
    depth_factor: np.ndarray  # (H*W,) float64: z-depth = floor distance * factor
    ray_offsets: np.ndarray  # (K,) float64 azimuth offsets from the yaw, radians

    @property
    def hfov(self) -> float:
        return horizontal_fov(self.vfov, self.width, self.height)


def horizontal_fov(vfov: float, width: int, height: int) -> float:
    return math.degrees(2 * math.atan(math.tan(math.radians(vfov) / 2) * width / height))


def camera_table(width: int, height: int, vfov: float, horizon: float) -> CameraTable:
    f = (height / 2) / math.tan(math.radians(vfov) / 2)
    xc = (np.arange(width) + 0.5 - width / 2) / f
    yc = -(np.arange(height) + 0.5 - height / 2) / f
    X, Y = np.meshgrid(xc, yc)
    th = math.radians(horizon)
    up = Y * math.cos(th) - math.sin(th)
    fwd = Y * math.sin(th) + math.cos(th)
    h = np.maximum(np.hypot(X, fwd), 1e-9)
    az = np.arctan2(X, fwd)
    step = math.atan(1.0 / f)  # one pixel at the centre
    bins = np.round(az / step).astype(np.int64).ravel()
    unique, inverse = np.unique(bins, return_inverse=True)
    norm = np.sqrt(X ** 2 + Y ** 2 + 1.0)
    slope = (up / h).ravel()
    return CameraTable(width, height, vfov, horizon, inverse.astype(np.int16 if len(unique) < 32767 else np.int32), slope,
                       (np.sqrt(1.0 + slope ** 2) / norm.ravel()), unique * step)


@numba.njit(cache=True, inline="always")
def _put(geo, col, k, n, t0, t1, bot, top, side_r, side_g, side_b, cap_r, cap_g, cap_b, block):
    geo[n, k, 0], geo[n, k, 1], geo[n, k, 2], geo[n, k, 3] = t0, t1, bot, top
    col[n, k, 0], col[n, k, 1], col[n, k, 2] = side_r, side_g, side_b
    col[n, k, 3], col[n, k, 4], col[n, k, 5], col[n, k, 6] = cap_r, cap_g, cap_b, block


@numba.njit(cache=True, inline="always")
def _put_block(geo, col, k, n, t0, t1, top, mat, face, px, pz, dx, dz, palette):
    lit = 0.8 if face == 0 else 1.0
    w = (pz + t0 * dz) if face == 0 else (px + t0 * dx)
    if w - math.floor(w) < 0.015:
        lit *= 0.88  # panel seams every metre
    _put(geo, col, k, n, t0, t1, 0.0, top, palette[mat, 0, 0] * lit, palette[mat, 0, 1] * lit,
         palette[mat, 0, 2] * lit, palette[mat, 1, 0], palette[mat, 1, 1], palette[mat, 1, 2], 1.0)


# The GIL is kept through the ray walk (~40 us at 224x224) and let go through `shade` (~380 us): a
# recorder's writer thread let in by the short walk kept the GIL through its step's Python while the
# render wanted it back between the two (bench/record_speed.py, "overhead split": +11-16% against
# +4-7% on expert episodes).
@numba.njit(cache=True, error_model="numpy")
def cast_rays(px, pz, yaw, offsets, block_top, block_mat, ox, oz, cell, ceiling, prims, palette,
              geo, col, ev_n, ray_dir, t_wall):
    """For each azimuth, the intervals of floor distance where the ray passes a block or primitive,
    front to back, with the colours of their sides and caps (constant along one azimuth).

    geo[e, k] = (t0, t1, bottom, top); col[e, k] = (side rgb, cap rgb, 1 for a block), event-major
    so the first events of neighbouring azimuths share cache lines. The list
    ends with a full-height wall (or the grid edge). Each primitive is tested only on the
    azimuths its bounding circle covers.
    """
    nz, nx = block_top.shape
    n_bins = offsets.shape[0]
    for k in range(n_bins):
        a = yaw + offsets[k]
        dx, dz = math.sin(a), math.cos(a)
        ray_dir[k, 0], ray_dir[k, 1] = dx, dz
        n = 0
        i, j, si, sj, tdx, tdz, tmx, tmz = dda_start(px, pz, dx, dz, ox, oz, cell)
        t_in, face = 0.0, 0
        t_wall[k] = MAX_DIST
        while t_in < MAX_DIST and n < MAX_EVENTS - 1:
            t_out = min(tmx, tmz)
            if i < 0 or j < 0 or i >= nz or j >= nx:
                _put_block(geo, col, k, n, t_in, 1e30, 1e30, 0, face, px, pz, dx, dz, palette)
                n += 1
                t_wall[k] = t_in
                break
            h = block_top[i, j]
            if h > 0:
                full = h >= ceiling
                _put_block(geo, col, k, n, t_in, 1e30 if full else t_out, h, block_mat[i, j], face, px, pz, dx, dz,
                           palette)
                n += 1
                if full:
                    t_wall[k] = t_in
                    break
            if tmx < tmz:
                t_in, face = tmx, 0
                tmx += tdx
                j += sj
            else:
                t_in, face = tmz, 1
                tmz += tdz
                i += si
        ev_n[k] = n
    lo_off, hi_off = offsets[0], offsets[n_bins - 1]
    for q in range(prims.shape[0]):
        box = prims[q, 0] == BOX
        if box:
            cx, cz = 0.5 * (prims[q, 1] + prims[q, 2]), 0.5 * (prims[q, 3] + prims[q, 4])
            rad = 0.5 * math.hypot(prims[q, 2] - prims[q, 1], prims[q, 4] - prims[q, 3])
        else:
            cx, cz, rad = prims[q, 1], prims[q, 2], prims[q, 3]
        d = math.hypot(cx - px, cz - pz)
        k0, k1 = 0, n_bins
        if d > rad + 1e-9:  # the azimuths the bounding circle covers
            half = math.asin(rad / d)
            phi = math.atan2(cx - px, cz - pz) - yaw
            phi = (phi + math.pi) % (2.0 * math.pi) - math.pi
            if phi + half < lo_off or phi - half > hi_off:
                continue
            k0 = np.searchsorted(offsets, phi - half)
            k1 = np.searchsorted(offsets, phi + half, side="right")
        r0, g0, b0 = prims[q, 7], prims[q, 8], prims[q, 9]
        for k in range(k0, k1):
            n = ev_n[k]
            if n >= MAX_EVENTS:
                continue
            dx, dz = ray_dir[k, 0], ray_dir[k, 1]
            if box:
                t0, t1, f = ray_box(px, pz, dx, dz, prims[q, 1], prims[q, 2], prims[q, 3], prims[q, 4])
            else:
                t0, t1 = ray_circle(px, pz, dx, dz, cx, cz, rad)
                f = 2
            if t1 <= 0.0 or t0 > t1 or t0 >= t_wall[k]:
                continue
            t0 = max(t0, 0.0)
            if f == 2:
                nxv, nzv = (px + t0 * dx - cx) / rad, (pz + t0 * dz - cz) / rad
                lit = 0.5 + 0.5 * max(0.0, -(nxv * dx + nzv * dz))
            else:
                lit = 0.78 if f == 0 else 0.95
            m = n
            while m > 0 and geo[m - 1, k, 0] > t0:
                geo[m, k, :] = geo[m - 1, k, :]
                col[m, k, :] = col[m - 1, k, :]
                m -= 1
            _put(geo, col, k, m, t0, t1, prims[q, 5], prims[q, 6], r0 * lit, g0 * lit, b0 * lit, r0, g0, b0, 0.0)
            ev_n[k] = n + 1


@numba.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)  # a recorder's writer thread runs meanwhile
def shade(bin_of_pixel, slope, depth_factor, plane_t, plane_kind, px, pz, cam_y, ray_dir, ceiling,
          geo, col, ev_n, ftex, gox, goz, rgb, depth):
    """Colour (and z-depth) of every pixel from the per-azimuth interval lists."""
    n_pix = bin_of_pixel.shape[0]
    inv_ceiling = 1.0 / ceiling
    for p in range(n_pix):
        k = bin_of_pixel[p]
        s = slope[p]
        hit_t, kind, e_hit = plane_t[p], 0, -1  # kind: 0 plane, 1 side, 2 top, 3 bottom
        for e in range(ev_n[k]):
            t0 = geo[e, k, 0]
            if t0 >= hit_t:
                break
            bot, top = geo[e, k, 2], geo[e, k, 3]
            y0 = cam_y + s * t0
            if bot <= y0 <= top:
                hit_t, kind, e_hit = t0, 1, e
                break
            t1 = min(geo[e, k, 1], hit_t)
            y1 = cam_y + s * t1
            if y0 > top and y1 <= top:
                hit_t, kind, e_hit = (top - cam_y) / s, 2, e
                break
            if y0 < bot and y1 >= bot:
                hit_t, kind, e_hit = (bot - cam_y) / s, 3, e
                break
        if kind == 0:
            if plane_kind[p] == 1:  # floor: its texture (room colour, tiles, grout lines)
                hx = px + hit_t * ray_dir[k, 0]
                hz = pz + hit_t * ray_dir[k, 1]
                u = min(max(int((hx - gox) * TEX_PER_M), 0), ftex.shape[1] - 1)
                v = min(max(int((hz - goz) * TEX_PER_M), 0), ftex.shape[0] - 1)
                r, g, b = ftex[v, u, 0], ftex[v, u, 1], ftex[v, u, 2]
            else:
                r, g, b = 0.94, 0.94, 0.91
        elif kind == 1:
            r, g, b = col[e_hit, k, 0], col[e_hit, k, 1], col[e_hit, k, 2]
            if col[e_hit, k, 6] > 0.0:  # block sides: skirting board, light falling off downwards
                hy = cam_y + s * hit_t
                lit = 0.88 + 0.12 * hy * inv_ceiling
                if hy < 0.08:
                    lit *= 0.55
                r, g, b = r * lit, g * lit, b * lit
        else:
            lit = 1.0 if kind == 2 else 0.5
            r, g, b = col[e_hit, k, 3] * lit, col[e_hit, k, 4] * lit, col[e_hit, k, 5] * lit
        fog = 255.0 - 76.5 * min(hit_t * (1.0 / 12.0), 1.0)  # colours are <= 1, so this stays <= 255
        rgb[p, 0] = np.uint8(r * fog)
        rgb[p, 1] = np.uint8(g * fog)
        rgb[p, 2] = np.uint8(b * fog)
        if depth.shape[0] > 0:
            depth[p] = hit_t * depth_factor[p]


def floor_texture(scene: Scene) -> tuple[np.ndarray, tuple[float, float]]:
    """Floor colour per 2.5 cm: room colour, 0.5 m tiles of two shades, darker grout lines."""
    x0, x1, z0, z1 = scene.bounds()
    w, h = int(np.ceil((x1 - x0) * TEX_PER_M)), int(np.ceil((z1 - z0) * TEX_PER_M))
    xs = x0 + (np.arange(w) + 0.5) / TEX_PER_M
    zs = z0 + (np.arange(h) + 0.5) / TEX_PER_M
    X, Z = np.meshgrid(xs, zs)
    j = np.clip(np.floor((X - scene.origin[0]) / scene.cell + 0.5).astype(int), 0, scene.shape[1] - 1)
    i = np.clip(np.floor((Z - scene.origin[1]) / scene.cell + 0.5).astype(int), 0, scene.shape[0] - 1)
    rid = scene.room[i, j]
    colour = np.where((rid >= 0)[..., None], scene.floor_palette[np.maximum(rid, 0)], 0.5)
    gx, gz = X * 2.0, Z * 2.0
    lit = np.where(((np.floor(gx) + np.floor(gz)) % 2) == 1, 0.93, 1.0)
    lit = lit * np.where((gx - np.floor(gx) < 0.05) | (gz - np.floor(gz) < 0.05), 0.8, 1.0)
    return np.ascontiguousarray(colour * lit[..., None], dtype=np.float32), (float(x0), float(z0))


class Renderer:
    """Renders one scene at one frame size; camera tables are cached per horizon, and the frames of
    the poses drawn last, up to `cache_bytes` (the last frame always), handed out read-only."""

    def __init__(self, scene: Scene, width: int, height: int, vfov: float, depth: bool,
                 cache_bytes: int = FRAME_CACHE_BYTES) -> None:
        self.scene = scene
        self.width, self.height, self.vfov, self.depth = width, height, vfov, depth
        self._tables: dict[float, CameraTable] = {}
        self._prims = np.ascontiguousarray(scene.primitives, dtype=np.float64)
        self._ftex, self._tex_origin = floor_texture(scene)
        self._palette = np.ascontiguousarray(scene.palette, dtype=np.float64)
        self._k = 0
        self._plane_cache: dict = {}
        self.cache_bytes = cache_bytes
        self._frames: OrderedDict[bytes, tuple] = OrderedDict()  # pose -> (rgb, depth), least recent first
        self._frames_bytes = 0
        self.hits = self.draws = 0  # frames handed out from the cache, and drawn

    def table(self, horizon: float) -> CameraTable:
        key = round(float(horizon), 4)
        if key not in self._tables:
            self._tables[key] = camera_table(self.width, self.height, self.vfov, key)
            self._alloc(max(t.ray_offsets.shape[0] for t in self._tables.values()))
        return self._tables[key]

    def _planes(self, t: CameraTable, cam_y: float) -> tuple[np.ndarray, np.ndarray]:
        """Floor distance to the floor (kind 1) or ceiling (kind 2) per pixel, cached."""
        key = (t.horizon, cam_y)
        if key not in self._plane_cache:
            s = t.slope
            with np.errstate(divide="ignore"):
                floor_t = np.where(s < -1e-12, cam_y / -s, np.inf)
                ceil_t = np.where(s > 1e-12, (self.scene.ceiling - cam_y) / s, np.inf)
            kind = np.where(s < -1e-12, 1, np.where(s > 1e-12, 2, 0)).astype(np.int8)
            plane_t = np.minimum(np.minimum(floor_t, ceil_t), 1e30).astype(np.float32)
            self._plane_cache[key] = (plane_t, kind)
        return self._plane_cache[key]

    def _alloc(self, k: int) -> None:
        if k <= self._k:
            return
        self._k = k
        self._ev = (np.zeros((MAX_EVENTS, k, 4)), np.zeros((MAX_EVENTS, k, 7), np.float32), np.zeros(k, np.int64))
        self._dir = np.zeros((k, 2))
        self._t_wall = np.zeros(k)

    def _cast(self, x: float, z: float, yaw_deg: float, t: CameraTable) -> None:
        s = self.scene
        cast_rays(x, z, math.radians(yaw_deg), t.ray_offsets, s.block_top, s.block_material, s.origin[0], s.origin[1],
                  s.cell, s.ceiling, self._prims, self._palette, *self._ev, self._dir, self._t_wall)

    def render(self, x: float, z: float, cam_y: float, yaw_deg: float, horizon: float):
        """(rgb uint8 HxWx3, depth float32 HxW metres or None), read-only: the frames drawn at this
        exact pose before while they are in the cache, else drawn now (and cached)."""
        key = _POSE.pack(x, z, cam_y, yaw_deg, horizon)
        frames = self._frames.get(key)
        if frames is not None:
            self._frames.move_to_end(key)
            self.hits += 1
            return frames
        rgb, depth = frames = self.draw(x, z, cam_y, yaw_deg, horizon)
        rgb.flags.writeable = False
        size = rgb.nbytes
        if depth is not None:
            depth.flags.writeable = False
            size += depth.nbytes
        self._frames[key] = frames
        self._frames_bytes += size
        while self._frames_bytes > self.cache_bytes and len(self._frames) > 1:  # the last one always stays
            old_rgb, old_depth = self._frames.popitem(last=False)[1]
            self._frames_bytes -= old_rgb.nbytes + (old_depth.nbytes if old_depth is not None else 0)
        return frames

    def clear_cache(self) -> None:
        self._frames.clear()
        self._frames_bytes = 0

    @property
    def cached_frames(self) -> int:
        return len(self._frames)

    @property
    def cached_bytes(self) -> int:
        return self._frames_bytes

    def draw(self, x: float, z: float, cam_y: float, yaw_deg: float, horizon: float):
        """(rgb uint8 HxWx3, depth float32 HxW metres or None), freshly drawn (no cache)."""
        self.draws += 1
        t = self.table(horizon)
        s = self.scene
        self._cast(x, z, yaw_deg, t)
        rgb = np.empty((self.height * self.width, 3), np.uint8)
        depth = np.empty(self.height * self.width if self.depth else 0, np.float32)
        plane_t, plane_kind = self._planes(t, cam_y)
        shade(t.bin_of_pixel, t.slope, t.depth_factor, plane_t, plane_kind, x, z, cam_y, self._dir, s.ceiling, *self._ev,
              self._ftex, self._tex_origin[0], self._tex_origin[1], rgb, depth)
        rgb = rgb.reshape(self.height, self.width, 3)
        return rgb, (depth.reshape(self.height, self.width) if self.depth else None)
