"""Gymnasium ids for the env, registered by an explicit call (no import side effects):

    import gymnasium as gym
    from objnav_data.env import register_envs
    register_envs()
    env = gym.make("ObjNav/Embedded-v0", split="val")   # passes gymnasium's env checker

`ObjNav/RoboTHOR-v0` is the challenge's val split on AI2-THOR (the 'thor' extra and its build).
"""

from __future__ import annotations

import gymnasium as gym

IDS = ("ObjNav/Embedded-v0", "ObjNav/RoboTHOR-v0")


def register_envs() -> tuple[str, ...]:
    """Register the ids with gymnasium (idempotent); returns them."""
    entries = {"ObjNav/Embedded-v0": "objnav_data.env.objectnav_env:make_env",
               "ObjNav/RoboTHOR-v0": "objnav_data.env.objectnav_env:robothor_env"}
    for env_id, entry in entries.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry, max_episode_steps=None)
    return IDS
