"""Scripted policies that work on any backend: a shortest-path expert and uniform random.

The expert descends the backend's geodesic distance to the nearest cell that sees the target,
turns to face the nearest target object, sets the camera horizon towards it, and stops once
the target is visible. It replans every step, so motion noise does not throw it off. It reads
the environment's privileged state (the controller and the episode), as experts do.
"""

from __future__ import annotations

import math

import numpy as np

from objnav_data.env.objectnav_env import ObjectNavEnv

TURN_TOLERANCE = 16.0  # degrees: a 30 degree turn step lands within 15 of any heading
HORIZONS = (-30.0, 0.0, 30.0, 60.0)


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


class ExpertPolicy:
    """Shortest-path expert; `__call__(env)` returns the next action index.

    Away from the goal it compares the geodesic distance at the end of a 0.25 m move in each
    of the 12 headings reachable by 30 degree turns and turns towards (or moves along) the best;
    a move that was blocked at this pose is not tried again. At a cell that sees the target it
    faces the nearest target object, sets the horizon towards it, and stops when it is visible.
    """

    name = "expert"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._blocked: list[tuple[float, float, float]] = []  # (x, z, heading) of failed moves
        self._attempts = 0

    def __call__(self, env: ObjectNavEnv) -> int:
        act = {n: i for i, n in enumerate(env.action_names)}
        if env.target_visible():
            return act["Stop"]
        m = env.last_event.metadata
        a = m["agent"]
        x, z, yaw, horizon = a["position"]["x"], a["position"]["z"], a["rotation"]["y"], a["cameraHorizon"]
        if env.t > 0 and not m["lastActionSuccess"] and m["lastAction"] == "MoveAhead":
            self._blocked.append((x, z, yaw))

        def blocked(heading: float) -> bool:
            return any(abs(bx - x) < 0.02 and abs(bz - z) < 0.02 and abs(_wrap(heading - bh)) < 10.0
                       for bx, bz, bh in self._blocked)
        target_type = env.episode.object_type
        geo = env.controller.geodesic_distance
        if geo(target_type, x, z) > 0.15:
            self._attempts = 0
            best_k, best_g = 0, math.inf
            for k in range(-5, 7):  # headings yaw + 30 k
                if blocked(yaw + 30.0 * k):
                    continue
                h = math.radians(yaw + 30.0 * k)
                g = geo(target_type, x + 0.25 * math.sin(h), z + 0.25 * math.cos(h))
                if g < best_g - 1e-6 or (abs(g - best_g) <= 1e-6 and abs(k) < abs(best_k)):
                    best_k, best_g = k, g
            if best_k == 0:
                return act["MoveAhead"]
            return act["RotateRight"] if best_k > 0 else act["RotateLeft"]
        # at a cell that sees the target: face it, set the horizon, and look around if needed
        objs = [o for o in m["objects"] if o["objectType"] == target_type]
        target = min(objs, key=lambda o: math.dist((o["position"]["x"], o["position"]["z"]), (x, z)))
        tx, ty, tz = target["position"]["x"], target["position"]["y"], target["position"]["z"]
        err = _wrap(math.degrees(math.atan2(tx - x, tz - z)) - yaw)
        if abs(err) > TURN_TOLERANCE:
            return act["RotateRight"] if err > 0 else act["RotateLeft"]
        self._attempts += 1
        if "LookDown" in act:
            pitch = math.degrees(math.atan2(a["position"]["y"] - ty, math.hypot(tx - x, tz - z)))
            order = sorted(HORIZONS, key=lambda h: abs(h - pitch))
            want = order[min(self._attempts // 3, len(order) - 1)]
            if horizon < want - 1:
                return act["LookDown"]
            if horizon > want + 1:
                return act["LookUp"]
        if self._attempts > 12:
            return act["Stop"]
        return act["MoveAhead"] if not blocked(yaw) else act["RotateRight"]


class RandomPolicy:
    """Uniformly random actions, Stop included, from its own seeded generator."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to forget between episodes: the generator runs on across them."""

    def __call__(self, env: ObjectNavEnv) -> int:
        return int(self.rng.integers(env.action_space.n))


POLICIES = ("expert", "random")


def make_policy(name: str, seed: int = 0):
    match name:
        case "expert":
            return ExpertPolicy()
        case "random":
            return RandomPolicy(seed)
    raise ValueError(f"unknown policy {name!r}; known: expert, random")


def run_episode(env: ObjectNavEnv, policy, options: dict | None = None, seed: int | None = None) -> dict:
    """One episode; returns the final info (success, spl, ...)."""
    env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):  # any callable env -> action is a policy; a reset is optional
        policy.reset()
    while True:
        _, _, terminated, truncated, info = env.step(policy(env))
        if terminated or truncated:
            return info
