"""Object and furniture types of the embedded simulator: shape, size, colour, placement.

Each object type is a few primitives in its own frame (base centre at the origin, +z its
front). Placements say where a type goes: `floor`, `surface` (table or counter top) or
`stand` (the Television, on a TV stand). Floor objects block movement, as in AI2-THOR.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from objnav_data.sim.scene import BOX, CYLINDER, SceneObject, object_id


@dataclass(frozen=True)
class Part:
    kind: int  # BOX or CYLINDER
    dx: float  # centre offset, object frame
    dz: float
    sx: float  # box: full width (x) and depth (z); cylinder: radius in sx
    sz: float
    y0: float  # above the object's base
    y1: float
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class ObjectKind:
    placement: str  # "floor" | "surface" | "stand"
    parts: tuple[Part, ...]
    radius: float  # footprint radius, for spacing and collision


def _cyl(r, y0, y1, rgb, dx=0.0, dz=0.0):
    return Part(CYLINDER, dx, dz, r, 0.0, y0, y1, rgb)


def _box(sx, sz, y0, y1, rgb, dx=0.0, dz=0.0):
    return Part(BOX, dx, dz, sx, sz, y0, y1, rgb)


OBJECT_KINDS: dict[str, ObjectKind] = {
    # the 12 targets
    "AlarmClock": ObjectKind("surface", (_box(0.14, 0.07, 0.0, 0.11, (0.15, 0.3, 0.85)),
                                         _box(0.10, 0.01, 0.02, 0.09, (0.95, 0.95, 0.9), dz=0.035)), 0.08),
    "Apple": ObjectKind("surface", (_cyl(0.045, 0.0, 0.085, (0.85, 0.1, 0.08)),
                                    _cyl(0.006, 0.085, 0.11, (0.35, 0.22, 0.1))), 0.05),
    "BaseballBat": ObjectKind("floor", (_cyl(0.035, 0.0, 0.84, (0.86, 0.7, 0.45)),
                                        _cyl(0.02, 0.84, 0.86, (0.2, 0.2, 0.2))), 0.06),
    "BasketBall": ObjectKind("floor", (_cyl(0.12, 0.0, 0.24, (0.95, 0.45, 0.08)),), 0.13),
    "Bowl": ObjectKind("surface", (_cyl(0.10, 0.0, 0.06, (0.96, 0.93, 0.82)),), 0.11),
    "GarbageCan": ObjectKind("floor", (_cyl(0.16, 0.0, 0.42, (0.28, 0.3, 0.33)),
                                       _cyl(0.17, 0.40, 0.44, (0.15, 0.15, 0.17))), 0.18),
    "HousePlant": ObjectKind("floor", (_cyl(0.13, 0.0, 0.26, (0.72, 0.35, 0.2)),
                                       _cyl(0.22, 0.26, 0.8, (0.12, 0.55, 0.15))), 0.22),
    "Laptop": ObjectKind("surface", (_box(0.34, 0.24, 0.0, 0.02, (0.75, 0.76, 0.8)),
                                     _box(0.34, 0.02, 0.0, 0.23, (0.08, 0.1, 0.18), dz=-0.12)), 0.2),
    "Mug": ObjectKind("surface", (_cyl(0.045, 0.0, 0.1, (0.98, 0.82, 0.08)),
                                  _box(0.02, 0.03, 0.02, 0.08, (0.98, 0.82, 0.08), dx=0.055)), 0.06),
    "SprayBottle": ObjectKind("surface", (_cyl(0.035, 0.0, 0.18, (0.05, 0.75, 0.8)),
                                          _box(0.03, 0.05, 0.18, 0.24, (0.95, 0.95, 0.95))), 0.05),
    "Television": ObjectKind("stand", (_box(1.0, 0.06, 0.08, 0.66, (0.04, 0.04, 0.06)),
                                       _box(0.9, 0.01, 0.12, 0.62, (0.1, 0.16, 0.28), dz=0.031),
                                       _box(0.25, 0.2, 0.0, 0.08, (0.1, 0.1, 0.1))), 0.5),
    "Vase": ObjectKind("surface", (_cyl(0.06, 0.0, 0.2, (0.55, 0.18, 0.68)),
                                   _cyl(0.035, 0.2, 0.28, (0.55, 0.18, 0.68))), 0.07),
    # distractors
    "Chair": ObjectKind("floor", (_box(0.45, 0.45, 0.0, 0.46, (0.45, 0.28, 0.14)),
                                  _box(0.45, 0.06, 0.46, 0.95, (0.45, 0.28, 0.14), dz=-0.2)), 0.3),
    "Book": ObjectKind("surface", (_box(0.2, 0.15, 0.0, 0.04, (0.2, 0.5, 0.3)),), 0.12),
    "Box": ObjectKind("floor", (_box(0.4, 0.4, 0.0, 0.35, (0.72, 0.55, 0.35)),), 0.27),
    "FloorLamp": ObjectKind("floor", (_cyl(0.04, 0.0, 1.4, (0.2, 0.2, 0.2)),
                                      _cyl(0.2, 1.4, 1.7, (0.98, 0.95, 0.8))), 0.2),
    "Pillow": ObjectKind("surface", (_box(0.45, 0.3, 0.0, 0.12, (0.9, 0.85, 0.95)),), 0.25),
    "Bottle": ObjectKind("surface", (_cyl(0.04, 0.0, 0.26, (0.2, 0.45, 0.2)),), 0.05),
}

DISTRACTOR_TYPES = ("Chair", "Book", "Box", "FloorLamp", "Pillow", "Bottle")


@dataclass(frozen=True)
class FurnitureKind:
    height: float
    side: tuple[float, float, float]
    top: tuple[float, float, float]
    surface: bool  # objects may stand on it


FURNITURE: dict[str, FurnitureKind] = {
    "Sofa": FurnitureKind(0.45, (0.35, 0.4, 0.55), (0.42, 0.47, 0.62), False),
    "CoffeeTable": FurnitureKind(0.45, (0.45, 0.3, 0.18), (0.6, 0.42, 0.26), True),
    "TVStand": FurnitureKind(0.5, (0.25, 0.22, 0.2), (0.32, 0.3, 0.28), True),
    "Shelf": FurnitureKind(1.6, (0.55, 0.38, 0.22), (0.62, 0.45, 0.28), False),
    "CounterTop": FurnitureKind(0.9, (0.85, 0.85, 0.82), (0.55, 0.55, 0.58), True),
    "DiningTable": FurnitureKind(0.75, (0.5, 0.33, 0.2), (0.66, 0.47, 0.3), True),
    "Bed": FurnitureKind(0.5, (0.85, 0.85, 0.9), (0.92, 0.92, 0.97), False),
    "Desk": FurnitureKind(0.75, (0.4, 0.4, 0.42), (0.58, 0.58, 0.6), True),
    "Dresser": FurnitureKind(0.9, (0.6, 0.45, 0.3), (0.68, 0.52, 0.36), True),
    "SideTable": FurnitureKind(0.6, (0.5, 0.36, 0.24), (0.62, 0.46, 0.32), True),
}


def make_object(object_type: str, x: float, base_y: float, z: float, facing: int, index: int) -> SceneObject:
    """Place an object of `object_type` with its base centre at (x, base_y, z).

    `facing` in {0, 1, 2, 3} turns its front to +z, +x, -z, -x (boxes stay axis-aligned).
    """
    kind = OBJECT_KINDS[object_type]
    rows = []
    for p in kind.parts:
        dx, dz, sx, sz = p.dx, p.dz, p.sx, p.sz
        for _ in range(facing % 4):  # rotate 90 degrees: (dx, dz) -> (dz, -dx), sizes swap
            dx, dz = dz, -dx
            sx, sz = (sz, sx) if p.kind == BOX else (sx, sz)
        cx, cz = x + dx, z + dz
        if p.kind == BOX:
            rows.append([BOX, cx - sx / 2, cx + sx / 2, cz - sz / 2, cz + sz / 2,
                         base_y + p.y0, base_y + p.y1, *p.rgb, index])
        else:
            rows.append([CYLINDER, cx, cz, sx, 0.0, base_y + p.y0, base_y + p.y1, *p.rgb, index])
    parts = np.array(rows, dtype=np.float64)
    top = float(parts[:, 6].max())
    cy = (base_y + top) / 2
    return SceneObject(object_id(object_type, x, cy, z), object_type, (float(x), float(cy), float(z)), parts,
                       blocks_movement=kind.placement == "floor")
