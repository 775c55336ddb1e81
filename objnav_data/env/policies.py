"""Scripted policies that work on any backend: a shortest-path expert and uniform random.

The expert descends the backend's geodesic distance to the nearest cell that sees the target,
turns to face the nearest target object, sets the camera horizon towards it, and stops once
the target is visible. It replans every step, so motion noise does not throw it off. It reads
the environment's privileged state (the controller and the episode), as experts do.
"""

from __future__ import annotations

import numpy as np

from objnav_data.env.objectnav_env import ObjectNavEnv
from objnav_data.sim.expert import ExpertMemory, expert_action


class ExpertPolicy:
    """Shortest-path expert; `__call__(env)` returns the next action index (the decision is
    `objnav_data.sim.expert.expert_action`, shared with the embedded ObjectNavExpertAction)."""

    name = "expert"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._memory = ExpertMemory()

    def __call__(self, env: ObjectNavEnv) -> int:
        act = {n: i for i, n in enumerate(env.action_names)}
        if env.target_visible():
            return act["Stop"]
        m = env.last_event.metadata
        name = expert_action(env.controller, env.episode.object_type, m, m["objects"], self._memory,
                             can_look="LookDown" in act, after_step=env.t > 0)
        return act[name]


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
