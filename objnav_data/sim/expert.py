"""The shortest-path expert's decision, on any controller with `geodesic_distance`: the env's
`ExpertPolicy` and the embedded `ObjectNavExpertAction` both take their next action from here.

Away from the goal it compares the geodesic distance at the end of a 0.25 m move in each of the 12
headings reachable by 30 degree turns and turns towards (or moves along) the best. Not tried: a
move that was blocked at this pose, one the embedded simulator's navigation says would collide,
and one back onto a position it left in its last few moves (beside a wall the interpolated distance
is not smooth, and two cells could each look nearer than the other: the expert paced between them
for hundreds of steps). At a cell that sees the target it faces the nearest target object, sets
the horizon towards it, and looks around; blocked facing it, it steps to the open neighbouring
pose at the goal cells nearest the target (a pose off a cell's centre may not see a small target
past a corner); after 12 tries there it gives up ("Stop").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

TURN_TOLERANCE = 16.0  # degrees: a 30 degree turn step lands within 15 of any heading
HORIZONS = (-30.0, 0.0, 30.0, 60.0)
TRAIL = 8  # positions the expert remembers having moved from
REVISIT = 0.1  # metres: a move ending this near a remembered position goes back (a step is 0.25)
GIVE_UP = 12  # actions at the goal cells without seeing the target before it stops


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


@dataclass
class ExpertMemory:
    """What the expert remembers within an episode."""

    blocked: list[tuple[float, float, float]] = field(default_factory=list)  # (x, z, heading) of failed moves
    attempts: int = 0  # actions spent at a goal cell without seeing the target
    trail: list[tuple[float, float]] = field(default_factory=list)  # the last TRAIL positions, latest last
    detour: float | None = None  # heading of a move to another pose at the goal cells, once turned to it


def _move_end(x: float, z: float, heading: float, blocked, nav) -> tuple[float, float] | None:
    """Where a 0.25 m move along `heading` ends, unless it failed at this pose before or the
    embedded simulator's navigation (`nav`, None elsewhere) says it would collide."""
    if blocked(heading):
        return None
    h = math.radians(heading)
    px, pz = x + 0.25 * math.sin(h), z + 0.25 * math.cos(h)
    if nav is not None and not nav.segment_clear(x, z, px, pz):
        return None
    return px, pz


def _detour(memory: ExpertMemory, yaw: float) -> str:
    """Turn to the detour's heading, then move along it (and forget it)."""
    err = _wrap(memory.detour - yaw)
    if abs(err) > TURN_TOLERANCE:
        return "RotateRight" if err > 0 else "RotateLeft"
    memory.detour = None
    return "MoveAhead"


def expert_action(controller, object_type: str, metadata: dict, objects: list[dict], memory: ExpertMemory,
                  can_look: bool, after_step: bool = True) -> str:
    """The next action name (MoveAhead, RotateLeft/Right, LookUp/Down, or Stop when it gives up);
    the caller handles a target already in view. `after_step`: the metadata is of an action taken
    in this episode (a failed MoveAhead then marks its heading blocked)."""
    a = metadata["agent"]
    x, z, yaw, horizon = a["position"]["x"], a["position"]["z"], a["rotation"]["y"], a["cameraHorizon"]
    if after_step and not metadata["lastActionSuccess"] and metadata["lastAction"] == "MoveAhead":
        memory.blocked.append((x, z, yaw))

    def blocked(heading: float) -> bool:
        return any(abs(bx - x) < 0.02 and abs(bz - z) < 0.02 and abs(_wrap(heading - bh)) < 10.0
                   for bx, bz, bh in memory.blocked)
    trail = memory.trail
    if not trail or math.dist(trail[-1], (x, z)) > 0.02:  # moved since the last decision
        trail.append((x, z))
        del trail[:-TRAIL]
    left = trail[:-1]  # the positions moved from before this one

    def goes_back(end: tuple[float, float]) -> bool:
        return any(math.dist(q, end) < REVISIT for q in left)
    geo = controller.geodesic_distance
    nav = getattr(controller, "navigation", None)  # the embedded simulator's: a move's collision known ahead
    if geo(object_type, x, z) > 0.15:
        memory.attempts, memory.detour = 0, None
        ahead = []  # (k, distance at the end of the move, whether it goes back) per open heading yaw + 30 k
        for k in range(-5, 7):
            end = _move_end(x, z, yaw + 30.0 * k, blocked, nav)
            if end is not None and math.isfinite(g := geo(object_type, *end)):  # (not into a wall)
                ahead.append((k, g, goes_back(end)))
        if any(not back for _, _, back in ahead):  # going back only when nothing else is open
            ahead = [a for a in ahead if not a[2]]
        best_k, best_g = None, math.inf
        for k, g, _ in ahead:
            if best_k is None or g < best_g - 1e-6 or (abs(g - best_g) <= 1e-6 and abs(k) < abs(best_k)):
                best_k, best_g = k, g
        if best_k == 0:
            return "MoveAhead"
        if best_k is None:  # nothing open: forget the moves that failed here (motion noise can make a
            # clear move fail; in a dead end that was its only way out) and turn on
            memory.blocked = [b for b in memory.blocked if abs(b[0] - x) >= 0.02 or abs(b[1] - z) >= 0.02]
            return "RotateRight"
        return "RotateRight" if best_k > 0 else "RotateLeft"
    # at a cell that sees the target: face it, set the horizon, and look around if needed
    if memory.detour is not None:  # on the way to a neighbouring pose
        return _detour(memory, yaw)
    objs = [o for o in objects if o["objectType"] == object_type]
    target = min(objs, key=lambda o: math.dist((o["position"]["x"], o["position"]["z"]), (x, z)))
    tx, ty, tz = target["position"]["x"], target["position"]["y"], target["position"]["z"]
    err = _wrap(math.degrees(math.atan2(tx - x, tz - z)) - yaw)
    if abs(err) > TURN_TOLERANCE:
        return "RotateRight" if err > 0 else "RotateLeft"
    memory.attempts += 1
    if can_look:
        pitch = math.degrees(math.atan2(a["position"]["y"] - ty, math.hypot(tx - x, tz - z)))
        order = sorted(HORIZONS, key=lambda h: abs(h - pitch))
        want = order[min(memory.attempts // 3, len(order) - 1)]
        if horizon < want - 1:
            return "LookDown"
        if horizon > want + 1:
            return "LookUp"
    if memory.attempts > GIVE_UP:
        return "Stop"
    if _move_end(x, z, yaw, blocked, nav) is not None:
        return "MoveAhead"  # nearer the target
    # blocked facing it (a stand, a wall corner): step to the open neighbouring pose nearest the target
    # within the goal cells, one not left in the last few moves (the off-centre pose may not see it)
    options = []
    for k in range(-5, 7):
        end = _move_end(x, z, yaw + 30.0 * k, blocked, nav)
        if end is not None and geo(object_type, *end) <= 0.15 and not goes_back(end):
            options.append((math.dist(end, (tx, tz)), abs(k), yaw + 30.0 * k))
    if not options:
        return "Stop"  # nowhere left to look from
    memory.detour = min(options)[2]
    return _detour(memory, yaw)
