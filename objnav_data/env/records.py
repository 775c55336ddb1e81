"""Typed records an `ObjectNavEnv` hands to whoever consumes its episodes (the recorder, the
learners, evaluation): what an episode is at reset, what each observation's state is, how it
ended. The gymnasium `info` dict is built from them in one place (`info_dict`), so its keys and
the records cannot drift apart.

    obs, info = env.reset()          # info["episode_start"]: EpisodeStart, info["record"]: StepRecord
    obs, r, term, trunc, info = env.step(a)   # info["record"]; at the end also info["episode_end"]
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

from objnav_data.dataset.episodes import Episode
from objnav_data.env.config import EnvConfig
from objnav_data.env.visit_grid import VisitGrid


def _pickled_as_fields(cls):
    """`cls` (a dataclass with slots) pickled as its constructor's arguments: a StepRecord takes
    3.9 us so against 6.1 with the Python `__getstate__` dataclasses give a class with slots, and
    the recorder's writer process and the env workers pickle one a step."""
    fields = operator.attrgetter(*cls.__slots__)
    cls.__reduce__ = lambda self: (cls, fields(self))
    return cls


@_pickled_as_fields
@dataclass(slots=True)
class TargetObject:
    """An object of the goal type where it stood at reset. Read-only by convention, as are the
    records below (a frozen dataclass sets each field through object.__setattr__: ~1k
    instructions a field, several objects and records an episode)."""

    object_id: str
    object_type: str
    position: tuple[float, float, float]


@dataclass
class EpisodeStart:
    """The episode as the env set it up: what a recording needs to describe and re-simulate it."""

    episode: Episode
    difficulty: str | None
    start_horizon: float  # the horizon the agent starts at (0 with 4 actions)
    noise_seed: int  # the embedded simulator's motion noise for this episode
    grid: VisitGrid  # the scene's reachable cells
    targets: tuple[TargetObject, ...]  # objects of the goal type
    config: EnvConfig


@_pickled_as_fields
@dataclass(slots=True)
class StepRecord:
    """The state an observation was taken in: after reset (step 0) or after the step-th action.
    `reward_breakdown` is what the action that led here earned (zeros at reset). Read-only by
    convention (not frozen: a frozen dataclass's constructor costs 2 us more on every env step)."""

    step: int
    position: tuple[float, float, float]
    rotation: float  # yaw, degrees
    horizon: float  # camera pitch, degrees, down positive
    last_action_success: bool
    target_visible: bool
    target_seen: bool  # visible now or at an earlier step of this episode
    cell: int  # reachable grid cell of the agent
    cell_visits: int  # visits of that cell this episode, this one included
    cells_visited: int
    n_grid: int
    path_length: float  # metres walked so far
    geodesic_distance: float | None  # to the nearest target-type object (None where not measured)
    reward: float
    reward_breakdown: dict[str, float]
    intrinsic_inputs: dict[str, float] | None  # the RND schemes' gate, d**t and count bonus


@_pickled_as_fields
@dataclass(slots=True)
class EpisodeEnd:
    """How an episode ended: the metrics of the task (spec section 6)."""

    success: bool
    spl: float
    shortest_path_length: float | None
    difficulty: str | None
    episode_length: int
    return_total: float
    ended_by: str  # "stop" | "max_steps"


def info_dict(step: StepRecord, episode: Episode, start: EpisodeStart | None = None,
              end: EpisodeEnd | None = None) -> dict:
    """The gymnasium `info` of an observation: the documented keys, and the records themselves."""
    info = {
        "scene": episode.scene, "episode_id": episode.id, "target": episode.object_type,
        "position": step.position, "rotation": step.rotation, "horizon": step.horizon,
        "last_action_success": step.last_action_success, "target_visible": step.target_visible,
        "target_seen": step.target_seen, "cell": step.cell, "cell_visits": step.cell_visits,
        "cells_visited": step.cells_visited, "n_grid": step.n_grid, "path_length": step.path_length,
        "geodesic_distance": step.geodesic_distance, "reward_breakdown": step.reward_breakdown,
        "step": step.step, "record": step,
    }
    if step.intrinsic_inputs is not None:
        info["intrinsic_inputs"] = step.intrinsic_inputs
    if start is not None:
        info.update(noise_seed=start.noise_seed, difficulty=start.difficulty,
                    shortest_path_length=episode.shortest_path_length, episode_start=start)
    if end is not None:
        info.update(success=end.success, spl=end.spl, shortest_path_length=end.shortest_path_length,
                    difficulty=end.difficulty, episode_length=end.episode_length, episode_end=end,
                    ended_by=end.ended_by, **{"return": end.return_total})
    return info
