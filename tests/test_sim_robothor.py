"""The RoboTHOR-approximate scenes run the real challenge episodes."""

import numpy as np
import pytest

from objnav_data.cli.main import main
from objnav_data.dataset.episodes import load_file
from objnav_data.env import make_env
from objnav_data.env.policies import ExpertPolicy, run_episode
from objnav_data.sim import EmbeddedController
from objnav_data.sim.robothor_check import check_scene


@pytest.mark.parametrize("scene,split,minimum", [
    ("FloorPlan_Train1_1", "train", 0.95), ("FloorPlan_Train7_4", "train", 0.95),
    ("FloorPlan_Val1_1", "val", 0.90), ("FloorPlan_Val3_2", "val", 0.90),
])
def test_geodesics_match_dataset(robothor_dir, scene, split, minimum):
    r = check_scene(scene, robothor_dir, (split,))
    assert r.starts_reachable == r.episodes
    assert r.fraction_within >= minimum and r.path_fraction_within >= minimum
    assert 0.97 < r.median_ratio < 1.06 and 0.97 < r.path_median_ratio < 1.06
    assert r.in_view == r.episodes  # every target can be seen from the floor (Val1_1's SprayBottle was not)


def test_expert_wins_where_targets_were_hidden(robothor_dir):
    """FloorPlan_Val3_5's Bowl and Mug stood on wall cells with no free cell beside them and its
    AlarmClock inside another object's block: 40 of its 120 val episodes could not be won. Every
    target is in view of the floor now, and the expert wins nearly all of the scene's episodes.
    Each episode's motion noise is seeded (the noise of an unseeded reset differs run to run, and
    over these 40 episodes the expert then won 0.925 to 1.0 of them: the test failed now and then)."""
    c = EmbeddedController("FloorPlan_Val3_5", dataset_dir=robothor_dir, width=16, height=16)
    assert all(c.goal_in_view(("type", t)) for t in ("Bowl", "Mug", "AlarmClock"))
    env = make_env(dataset_dir=str(robothor_dir), split="val", scenes=("FloorPlan_Val3_5",), width=16, height=16,
                   order="sequential")
    results = [run_episode(env, ExpertPolicy(), options={"episode_index": k, "noise_seed": k})
               for k in range(0, 120, 3)]
    assert np.mean([r["success"] for r in results]) >= 0.95


def test_one_object_per_scene_and_target_type(robothor_dir):
    """RoboTHOR has one object of each target type per scene (the dataset names it); so do the
    approximations, and GetShortestPath to it ends on one of its episodes' path ends."""
    for name in ("FloorPlan_Val1_1", "FloorPlan_Val3_5", "FloorPlan_Train4_2"):
        split = "val" if "Val" in name else "train"
        episodes = load_file(robothor_dir / split / "episodes" / f"{name}.json.gz", split)
        c = EmbeddedController(name, dataset_dir=robothor_dir, width=32, height=24)
        types = [o["objectType"] for o in c.last_event.metadata["objects"]]
        assert sorted(types) == sorted({e.object_type for e in episodes})  # each exactly once
        ends = {e.object_type: set() for e in episodes}
        for e in episodes:
            ends[e.object_type].add((round(e.shortest_path[-1][0], 3), round(e.shortest_path[-1][2], 3)))
        for e in episodes[::15]:
            x, _, z = e.initial_position
            corners = c.step("GetShortestPath", objectType=e.object_type,
                             position={"x": x, "y": 0.0, "z": z}).metadata["actionReturn"]["corners"]
            assert (round(corners[-1]["x"], 3), round(corners[-1]["z"], 3)) in ends[e.object_type]


def test_real_episode_runs_in_embedded_controller(robothor_dir):
    episodes = load_file(robothor_dir / "val" / "episodes" / "FloorPlan_Val2_1.json.gz", "val")
    c = EmbeddedController("FloorPlan_Val2_1", dataset_dir=robothor_dir, width=64, height=48)
    types = {o["objectType"] for o in c.last_event.metadata["objects"]}
    assert {e.object_type for e in episodes} <= types
    for e in episodes[::20]:
        x, y, z = e.initial_position
        ev = c.step("TeleportFull", x=x, y=y, z=z, rotation=e.initial_orientation, horizon=e.initial_horizon,
                    standing=True)
        assert ev.metadata["lastActionSuccess"], ev.metadata["errorMessage"]
        geo = c.geodesic_distance(e.object_type)
        assert geo < e.shortest_path_length + 1.5  # goal cells see the object, near the dataset's path end


def test_test_split_scene_is_refused(robothor_dir):
    with pytest.raises(Exception, match="no episodes with shortest paths"):
        EmbeddedController("FloorPlan_test-challenge1_1", dataset_dir=robothor_dir)


def test_sim_check_command(robothor_dir, capsys):
    assert main(["sim-check", str(robothor_dir), "--splits", "val", "--scenes", "FloorPlan_Val1_2", "--json"]) == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert report["val"]["scenes"] == 1 and report["val"]["episodes"] == 120
    assert report["val"]["fraction_within"] >= 0.9 and report["val"]["path_fraction_within"] >= 0.9
    assert report["val"]["in_view"] == 120 and report["val"]["in_view_fraction"] == 1.0
