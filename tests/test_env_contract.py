"""One contract for ObjectNavEnv over any controller: embedded always, AI2-THOR where it runs.

AI2-THOR runs only with OBJNAV_THOR=1, the `thor` extra and a Unity build (network or cache, and a
display or Vulkan); otherwise its cases are skipped with that reason.
"""

import importlib.util
import math
import os

import numpy as np
import pytest

from objnav_data.env import ACTIONS_6, make_env
from objnav_data.dataset.task import TARGET_TYPES

INFO_KEYS = {"scene", "episode_id", "target", "position", "rotation", "horizon", "last_action_success",
             "target_visible", "target_seen", "cell", "cell_visits", "cells_visited", "n_grid", "path_length",
             "geodesic_distance", "reward_breakdown"}
END_KEYS = {"success", "spl", "shortest_path_length", "difficulty", "episode_length"}


def _thor_reason():
    if os.environ.get("OBJNAV_THOR") != "1":
        return "AI2-THOR contract runs only with OBJNAV_THOR=1 and a Unity build"
    if importlib.util.find_spec("ai2thor") is None:
        return "ai2thor is not installed (pip install 'objnav[thor]')"
    return None


BACKENDS = [pytest.param("embedded", id="embedded"),
            # the env's AI2-THOR backend code (ai2thor's Controller and its metrics helpers) on the
            # embedded controller through the offline run mode: the same path as real AI2-THOR
            pytest.param("thor-offline", id="thor-offline"),
            pytest.param("thor", id="thor", marks=pytest.mark.skipif(_thor_reason() is not None,
                                                                        reason=_thor_reason() or ""))]


@pytest.fixture(scope="module", params=BACKENDS)
def env(request, robothor_dir):
    if request.param == "embedded":
        e = make_env(split="val", procedural_scenes=2, episodes_per_scene=12, width=64, height=48, max_steps=30,
                     reward="explore-till-seen-count", seed=5)
    elif request.param == "thor-offline":
        from objnav_data.sim.offline_thor import offline_ai2thor

        with offline_ai2thor(robothor_dir):
            e = make_env(sim="thor", dataset_dir=str(robothor_dir), split="val", scenes=("FloorPlan_Val1_1",),
                         width=64, height=48, max_steps=30, reward="explore-till-seen-count")
    else:
        e = make_env(sim="thor", dataset_dir=str(robothor_dir), split="val", scenes=("FloorPlan_Val1_1",),
                     width=64, height=48, max_steps=30, reward="explore-till-seen-count")
    yield e
    e.close()


def test_reset_contract(env):
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert obs["rgb"].shape == (48, 64, 3) and obs["goal"] == TARGET_TYPES.index(info["target"])
    assert INFO_KEYS <= set(info) and info["cell_visits"] == 1 and info["cells_visited"] == 1
    assert info["n_grid"] == len(env.counts) > 10 and info["path_length"] == 0.0
    assert math.isfinite(info["geodesic_distance"])


def test_step_contract_counts_and_truncation(env):
    _, info0 = env.reset(seed=2)
    rng = np.random.default_rng(0)
    total_steps = 0
    while True:
        action = int(rng.integers(5))  # never Stop: run to truncation
        obs, reward, terminated, truncated, info = env.step(action)
        total_steps += 1
        assert env.observation_space.contains(obs) and isinstance(reward, float)
        assert INFO_KEYS <= set(info)
        assert reward == pytest.approx(sum(info["reward_breakdown"].values()))
        assert env.counts.sum() == total_steps + 1  # the start counts once, every step once more
        assert info["cells_visited"] == np.count_nonzero(env.counts)
        assert info["cell_visits"] == env.counts[info["cell"]]
        if terminated or truncated:
            break
    assert truncated and not terminated and total_steps == 30
    assert END_KEYS <= set(info) and info["success"] is False and info["spl"] == 0.0
    assert info["episode_length"] == 30


def test_stop_ends_episode_success_iff_visible(env):
    env.reset(seed=3)
    visible = env.target_visible()
    _, reward, terminated, truncated, info = env.step(ACTIONS_6.index("Stop"))
    assert terminated and not truncated and info["success"] == visible
    with pytest.raises(Exception, match="after the episode ended"):
        env.step(0)


def test_path_length_accumulates_moves(env):
    env.reset(seed=4)
    start = env.last_event.metadata["agent"]["position"]
    moved = 0.0
    for _ in range(6):
        _, _, _, _, info = env.step(0)
        moved = info["path_length"]
    end = env.last_event.metadata["agent"]["position"]
    assert moved >= math.hypot(end["x"] - start["x"], end["z"] - start["z"]) - 1e-9
