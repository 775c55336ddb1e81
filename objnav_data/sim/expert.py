"""The shortest-path expert's decision, on any controller with `geodesic_distance`: the env's
`ExpertPolicy` and the embedded `ObjectNavExpertAction` both take their next action from here.

Away from the goal it compares the geodesic distance at the end of a 0.25 m move in each of the 12
headings reachable by 30 degree turns and turns towards (or moves along) the best; a move that was
blocked at this pose is not tried again. At a cell that sees the target it faces the nearest target
object, sets the horizon towards it, and looks around; after 12 tries there it gives up ("Stop").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

TURN_TOLERANCE = 16.0  # degrees: a 30 degree turn step lands within 15 of any heading
HORIZONS = (-30.0, 0.0, 30.0, 60.0)


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


@dataclass
class ExpertMemory:
    """What the expert remembers within an episode."""

    blocked: list[tuple[float, float, float]] = field(default_factory=list)  # (x, z, heading) of failed moves
    attempts: int = 0  # actions spent at a goal cell without seeing the target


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
    geo = controller.geodesic_distance
    if geo(object_type, x, z) > 0.15:
        memory.attempts = 0
        best_k, best_g = 0, math.inf
        for k in range(-5, 7):  # headings yaw + 30 k
            if blocked(yaw + 30.0 * k):
                continue
            h = math.radians(yaw + 30.0 * k)
            g = geo(object_type, x + 0.25 * math.sin(h), z + 0.25 * math.cos(h))
            if g < best_g - 1e-6 or (abs(g - best_g) <= 1e-6 and abs(k) < abs(best_k)):
                best_k, best_g = k, g
        if best_k == 0:
            return "MoveAhead"
        return "RotateRight" if best_k > 0 else "RotateLeft"
    # at a cell that sees the target: face it, set the horizon, and look around if needed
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
    if memory.attempts > 12:
        return "Stop"
    return "MoveAhead" if not blocked(yaw) else "RotateRight"
