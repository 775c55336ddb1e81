"""The embedded simulator's scene: a 2.5D block grid plus object primitives.

Geometry lives on a grid of square cells (the 0.25 m navigation grid). Each cell holds a block
rising from the floor (`block_top` metres; 0 is open floor, `ceiling` or more is a wall) with a
material, and the room it belongs to. Objects are lists of primitives (boxes and upright
cylinders) with continuous positions, so they need not align with the grid.

World frame as AI2-THOR: y up, the floor in the x/z plane, yaw 0 faces +z, 90 faces +x.
Cell (i, j) is row i along z, column j along x; its centre is `origin + (j, i) * cell`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AGENT_HEIGHT = 0.9009997  # RoboTHOR LoCoBot: agent (and camera) height above the floor, metres
CEILING = 2.6
AGENT_RADIUS = 0.08  # collision radius: the 0.25 m grid leaves 4.5 cm of play in a one-cell corridor

BOX, CYLINDER = 0, 1
# primitive row: kind, a, b, c, d, y0, y1, r, g, b, object index
#   box: a..d = x0, x1, z0, z1; cylinder: a, b = centre x, z; c = radius
PRIM_FIELDS = 11


@dataclass(frozen=True)
class SceneObject:
    """One object instance: AI2-THOR style id and type, centre position, primitive rows, and where a
    path to it ends (`approach`: floor points (x, z); empty: the reachable points nearest it)."""

    object_id: str
    object_type: str
    position: tuple[float, float, float]
    parts: np.ndarray  # (k, PRIM_FIELDS) float64
    blocks_movement: bool = False
    approach: tuple[tuple[float, float], ...] = ()


@dataclass
class Scene:
    name: str
    origin: tuple[float, float]  # world (x, z) of the centre of cell (0, 0)
    cell: float
    block_top: np.ndarray  # (nz, nx) float32, metres
    block_material: np.ndarray  # (nz, nx) int32, index into palette
    room: np.ndarray  # (nz, nx) int32, room index (floor colour), -1 outside
    palette: np.ndarray  # (n_materials, 2, 3) float32: side and top colours, 0..1
    floor_palette: np.ndarray  # (n_rooms, 3) float32
    objects: list[SceneObject]
    ceiling: float = CEILING
    family: str = "procedural"  # "procedural" or "robothor-approx"
    start_hint: tuple[float, float] | None = None  # a reachable (x, z) to seed reachability
    primitives: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        rows = [p for o in self.objects for p in o.parts]
        self.primitives = np.array(rows, dtype=np.float64).reshape(-1, PRIM_FIELDS)
        self.block_top = np.ascontiguousarray(self.block_top, dtype=np.float32)
        self.block_material = np.ascontiguousarray(self.block_material, dtype=np.int32)

    @property
    def shape(self) -> tuple[int, int]:
        return self.block_top.shape

    def cell_of(self, x: float, z: float) -> tuple[int, int]:
        """(row, column) of the cell holding world point (x, z); may be outside the grid."""
        return (int(np.floor((z - self.origin[1]) / self.cell + 0.5)),
                int(np.floor((x - self.origin[0]) / self.cell + 0.5)))

    def centre_of(self, i: int, j: int) -> tuple[float, float]:
        return (self.origin[0] + j * self.cell, self.origin[1] + i * self.cell)

    def bounds(self) -> tuple[float, float, float, float]:
        """World (x_min, x_max, z_min, z_max) of the grid's outer edges."""
        nz, nx = self.shape
        h = self.cell / 2
        return (self.origin[0] - h, self.origin[0] + (nx - 1) * self.cell + h,
                self.origin[1] - h, self.origin[1] + (nz - 1) * self.cell + h)


def box(x0: float, x1: float, z0: float, z1: float, y0: float, y1: float, rgb, obj: int) -> list[float]:
    return [BOX, x0, x1, z0, z1, y0, y1, *rgb, obj]


def cylinder(cx: float, cz: float, radius: float, y0: float, y1: float, rgb, obj: int) -> list[float]:
    return [CYLINDER, cx, cz, radius, 0.0, y0, y1, *rgb, obj]


def object_id(object_type: str, x: float, y: float, z: float) -> str:
    """AI2-THOR's id form: `Type|+x.xx|+y.yy|+z.zz`."""
    return f"{object_type}|{x:+.2f}|{y:+.2f}|{z:+.2f}"
