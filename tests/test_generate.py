"""Procedural episode datasets in the RoboTHOR format, read by the dataset tools."""

import json
import math

import numpy as np

from objnav_data.cli.main import main
from objnav_data.dataset.episodes import load_split
from objnav_data.sim import EmbeddedController
from objnav_data.sim.procedural import generate_scene
from objnav_data.dataset.task import TARGET_TYPES


def test_generate_writes_challenge_format(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", "--scenes", "2", "--episodes-per-scene", "12", "--out", str(out)]) == 0
    train = load_split(out, "train")
    val = load_split(out, "val")
    assert len(train) == 24 and len(val) == 24
    assert {e.scene for e in train} == {"Procedural_Train1", "Procedural_Train2"}
    assert {e.scene for e in val} == {"Procedural_Val1", "Procedural_Val2"}
    assert sorted(e.object_type for e in train[:12]) == sorted(TARGET_TYPES)  # targets cycle over all 12
    for e in train + val:
        assert e.initial_horizon == 30 and e.initial_orientation % 30 == 0
        corners = e.shortest_path
        assert corners[0][0] == e.initial_position[0] and corners[0][2] == e.initial_position[2]
        length = sum(math.dist((a[0], a[2]), (b[0], b[2])) for a, b in zip(corners, corners[1:]))
        assert abs(length - e.shortest_path_length) < 1e-9
    capsys.readouterr()
    assert main(["splits", str(out), "--split", "train", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 24


def test_generated_paths_reach_a_view_of_the_target(tmp_path):
    main(["generate", "--scenes", "1", "--episodes-per-scene", "12", "--splits", "val", "--out", str(tmp_path)])
    episodes = load_split(tmp_path, "val")
    c = EmbeddedController("Procedural_Val1", width=64, height=64, agentType="deterministic")
    seen = 0
    for e in episodes:
        end = e.shortest_path[-1]
        c.step("TeleportFull", x=end[0], y=0.9, z=end[2], rotation=0, horizon=0, standing=True)
        found = False
        for horizon in (0, 30, 60, -30):
            for yaw in range(0, 360, 30):
                ev = c.step("TeleportFull", x=end[0], y=0.9, z=end[2], rotation=yaw, horizon=horizon, standing=True)
                if any(o["visible"] and o["objectType"] == e.object_type for o in ev.metadata["objects"]):
                    found = True
                    break
            if found:
                break
        seen += found
    assert seen >= 11  # from the path's end the target can be seen (turning and looking)


def test_scene_families_disjoint_and_deterministic():
    a, b = generate_scene("Procedural_Train3"), generate_scene("Procedural_Train3")
    assert np.array_equal(a.block_top, b.block_top) and [o.object_id for o in a.objects] == [o.object_id for o in b.objects]
    trains = {generate_scene(f"Procedural_Train{k}").block_top.tobytes() for k in range(1, 4)}
    vals = {generate_scene(f"Procedural_Val{k}").block_top.tobytes() for k in range(1, 4)}
    assert len(trains) == 3 and len(vals) == 3 and not trains & vals


def test_generate_rejects_bad_counts(tmp_path, capsys):
    assert main(["generate", "--scenes", "0", "--out", str(tmp_path)]) == 2
    assert "at least 1" in capsys.readouterr().err
