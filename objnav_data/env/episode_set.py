"""The episodes an environment draws from: a RoboTHOR-format dataset or procedural scenes.

Difficulty is assigned over the whole split before any filter (spec section 2), so a filtered
set keeps the split's own thresholds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from objnav_data.dataset.difficulty import assign, thresholds
from objnav_data.dataset.episodes import Episode, load_split
from objnav_data.errors import ObjnavError
from objnav_data.dataset.task import DIFFICULTIES, TARGET_TYPES


@dataclass(frozen=True)
class EpisodeFilter:
    scenes: tuple[str, ...] = ()
    targets: tuple[str, ...] = ()
    difficulties: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        bad = set(self.targets) - set(TARGET_TYPES)
        if bad:
            raise ObjnavError(f"unknown target type(s) {sorted(bad)}; known: {', '.join(TARGET_TYPES)}")
        bad = set(self.difficulties) - set(DIFFICULTIES)
        if bad:
            raise ObjnavError(f"unknown difficulty {sorted(bad)}; known: {', '.join(DIFFICULTIES)}")


@dataclass
class EpisodeSet:
    episodes: list[Episode]
    difficulty: list[str | None]  # per episode, None where the split has no path lengths
    by_id: dict[str, int] = field(init=False)

    def __post_init__(self) -> None:
        self.by_id = {e.id: i for i, e in enumerate(self.episodes)}

    def __len__(self) -> int:
        return len(self.episodes)


def _with_difficulty(episodes: list[Episode], flt: EpisodeFilter, where: str) -> EpisodeSet:
    if all(e.shortest_path_length is not None for e in episodes) and episodes:
        lengths = np.array([e.shortest_path_length for e in episodes])
        diff = [DIFFICULTIES[d] for d in assign(lengths, thresholds(lengths))]
    else:
        diff = [None] * len(episodes)
    keep = [i for i, e in enumerate(episodes)
            if (not flt.scenes or e.scene in flt.scenes)
            and (not flt.targets or e.object_type in flt.targets)
            and (not flt.difficulties or diff[i] in flt.difficulties)]
    if not keep and flt.difficulties and episodes and diff[0] is None:
        raise ObjnavError(f"{where}: its episodes carry no shortest path lengths (the challenge's test split), so "
                          "they have no difficulty; leave the difficulty filter out")
    if not keep:
        raise ObjnavError(f"{where}: no episode matches scenes={list(flt.scenes)} targets={list(flt.targets)} "
                          f"difficulties={list(flt.difficulties)}")
    return EpisodeSet([episodes[i] for i in keep], [diff[i] for i in keep])


def dataset_episode_set(dataset_dir: str | Path, split: str, flt: EpisodeFilter = EpisodeFilter()) -> EpisodeSet:
    return _with_difficulty(load_split(dataset_dir, split), flt, f"{dataset_dir}/{split}")


def procedural_episode_set(split: str, n_scenes: int, episodes_per_scene: int, seed: int = 0,
                           flt: EpisodeFilter = EpisodeFilter()) -> EpisodeSet:
    """Episodes generated in memory for `n_scenes` procedural scenes of the split's family."""
    from objnav_data.dataset.episodes import parse_episode
    from objnav_data.sim import EmbeddedController
    from objnav_data.sim.generate import scene_episodes
    from objnav_data.sim.procedural import scene_names

    if split not in ("train", "val"):
        raise ObjnavError(f"procedural scenes come in splits train and val, not {split!r}")
    names = [n for n in scene_names(split, n_scenes) if not flt.scenes or n in flt.scenes]
    if not names:
        raise ObjnavError(f"none of the scenes {list(flt.scenes)} is among the first {n_scenes} {split} scenes")
    controller = EmbeddedController(names[0], width=16, height=16, agentType="deterministic")
    episodes = []
    for name in names:
        controller.reset(name)
        raw = scene_episodes(controller, episodes_per_scene, seed)
        episodes += [parse_episode(Path(f"<procedural {name}>"), i, ep, split, True) for i, ep in enumerate(raw)]
    controller.stop()
    return _with_difficulty(episodes, EpisodeFilter(targets=flt.targets, difficulties=flt.difficulties),
                            f"procedural {split}")
