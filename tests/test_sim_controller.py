"""The AI2-THOR controller contract of the embedded simulator."""

import math

import numpy as np
import pytest
import yaml

from objnav_data.sim import EmbeddedController, SimulatorError
from objnav_data.sim.scene import AGENT_HEIGHT
from objnav_data.dataset.task import TARGET_TYPES

from conftest import SHARED_DATASET

CONFIG = SHARED_DATASET.parent / "challenge_config.yaml"


@pytest.fixture(scope="module")
def ctrl():
    c = EmbeddedController("Procedural_Train1", agentType="deterministic", width=96, height=96)
    yield c
    c.stop()


def test_event_contract(ctrl):
    e = ctrl.step("Pass")
    assert e.frame.shape == (96, 96, 3) and e.frame.dtype == np.uint8
    m = e.metadata
    for key in ("agent", "objects", "lastActionSuccess", "errorMessage", "actionReturn", "sceneName"):
        assert key in m
    assert set(m["agent"]["position"]) == {"x", "y", "z"} and set(m["agent"]["rotation"]) == {"x", "y", "z"}
    assert isinstance(m["agent"]["cameraHorizon"], float)
    assert m["sceneName"] == "Procedural_Train1" and m["lastActionSuccess"] is True and m["errorMessage"] == ""
    types = {o["objectType"] for o in m["objects"]}
    assert set(TARGET_TYPES) <= types  # every target type is in every procedural scene
    for o in m["objects"]:
        assert set(o) >= {"objectId", "objectType", "position", "visible", "distance"}
        t, x, y, z = o["objectId"].split("|")
        assert t == o["objectType"] and all(v[0] in "+-" and len(v.split(".")[1]) == 2 for v in (x, y, z))
        assert isinstance(o["visible"], bool) and isinstance(o["distance"], float)
    assert e.depth_frame is None and ctrl.last_event is e
    assert (e.screen_width, e.screen_height) == (96, 96)


def test_event_attributes_match_ai2thors_for_images_not_rendered(ctrl):
    """Programs test `event.instance_segmentation_frame is not None` and the like: every attribute
    ai2thor.server.Event sets up, with the value it has when that image was not asked for."""
    server = pytest.importorskip("ai2thor.server")
    meta = {"screenWidth": 96, "screenHeight": 96, "objects": [], "agent": {}}
    real = server.Event(meta)
    ours = ctrl.step("Pass")
    for name, value in vars(real).items():
        if name in ("metadata", "frame", "depth_frame", "events", "screen_width", "screen_height"):
            continue
        assert hasattr(ours, name), name
        got = getattr(ours, name)
        assert (got is None) if value is None else (type(value)(got) == value), (name, got, value)


def test_dict_form_and_context_manager():
    with EmbeddedController("Procedural_Val1", width=32, height=24) as c:
        e = c.step(dict(action="RotateRight", degrees=90))
        assert e.metadata["lastActionSuccess"] and e.frame.shape == (24, 32, 3)


def test_challenge_config_initialize_keys_accepted():
    init = yaml.safe_load(CONFIG.read_text())["initialize"]
    c = EmbeddedController(**init, width=64, height=48)
    assert c.fov == pytest.approx(63.453048374758716) and c.stochastic
    assert c.last_event.metadata["fov"] == pytest.approx(63.453048374758716)


@pytest.mark.parametrize("kwargs,match", [
    ({"fieldOfVeiw": 60}, r"unknown initialize key\(s\) \[.fieldOfVeiw.\]"),
    ({"gridSize": 0.5}, "gridSize must be 0.25"),
    ({"width": 0}, "width must be an int"),
    ({"visibilityDistance": -1.0}, "visibilityDistance must be a positive number"),
    ({"agentMode": "default"}, "agentMode must be 'locobot'"),
    ({"agentType": "noisy"}, "agentType must be"),
    ({"renderDepthImage": "yes"}, "renderDepthImage must be True or False"),
    ({"frame_cache_bytes": -1}, "frame_cache_bytes must be a whole number of bytes from 0"),
    ({"frame_cache_bytes": 1.5}, "frame_cache_bytes must be a whole number of bytes from 0"),
])
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises((SimulatorError, TypeError), match=match):
        EmbeddedController(**kwargs)


def test_unknown_scene_is_a_clear_error():
    with pytest.raises(SimulatorError, match="unknown scene 'Kitchen_3'"):
        EmbeddedController("Kitchen_3")
    with pytest.raises(SimulatorError, match="Procedural_Train<k>"):
        EmbeddedController("Procedural_Test4")


def _pose(e):
    a = e.metadata["agent"]
    return a["position"]["x"], a["position"]["z"], a["rotation"]["y"], a["cameraHorizon"]


def _open_spot(ctrl):
    """A reachable cell whose 2-cell neighbourhood is all reachable."""
    r = ctrl.navigation.reachable
    for i, j in np.argwhere(r):
        if i >= 2 and j >= 2 and r[i - 2:i + 3, j - 2:j + 3].all():
            return ctrl.scene.centre_of(i, j)
    raise AssertionError("no open spot")


def test_motion_deterministic(ctrl):
    x, z = _open_spot(ctrl)
    assert ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=90, horizon=0, standing=True).metadata["lastActionSuccess"]
    e = ctrl.step("MoveAhead")
    px, pz, yaw, _ = _pose(e)
    assert (px, pz) == pytest.approx((x + 0.25, z)) and yaw == 90
    px, pz, yaw, _ = _pose(ctrl.step("RotateLeft"))
    assert yaw == pytest.approx(60)
    px, pz, yaw, _ = _pose(ctrl.step("RotateRight", degrees=60))
    assert yaw == pytest.approx(120)
    e = ctrl.step("MoveAhead", moveMagnitude=0.1)
    assert (e.metadata["agent"]["position"]["x"], e.metadata["agent"]["position"]["z"]) == pytest.approx(
        (px + 0.1 * math.sin(math.radians(120)), pz + 0.1 * math.cos(math.radians(120))))


def test_horizon_limits(ctrl):
    x, z = _open_spot(ctrl)
    ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0, standing=True)
    assert ctrl.step("LookDown").metadata["agent"]["cameraHorizon"] == 30
    assert ctrl.step("LookDown").metadata["agent"]["cameraHorizon"] == 60
    e = ctrl.step("LookDown")  # AI2-THOR clamps the camera (60 deg down, 30 up) and succeeds
    assert e.metadata["lastActionSuccess"] and e.metadata["agent"]["cameraHorizon"] == 60
    for _ in range(3):
        ctrl.step("LookUp")
    assert ctrl.last_event.metadata["agent"]["cameraHorizon"] == -30
    e = ctrl.step("LookUp")
    assert e.metadata["lastActionSuccess"] and e.metadata["agent"]["cameraHorizon"] == -30
    assert ctrl.step("LookDown", degrees=45).metadata["agent"]["cameraHorizon"] == 15


def test_blocked_move_fails_and_keeps_pose(ctrl):
    r = ctrl.navigation.reachable
    # a reachable cell with a wall right in front (+z)
    for i, j in np.argwhere(r):
        if ctrl.scene.block_top[i + 1, j] > 2:
            break
    x, z = ctrl.scene.centre_of(i, j)
    ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0, standing=True)
    before = _pose(ctrl.last_event)
    frame_before = ctrl.last_event.frame
    e = ctrl.step("MoveAhead")
    assert not e.metadata["lastActionSuccess"] and "blocked" in e.metadata["errorMessage"]
    assert _pose(e) == before
    # the unchanged pose hands out the same frame; frames are read-only, as AI2-THOR's are
    assert np.array_equal(e.frame, frame_before) and not e.frame.flags.writeable
    with pytest.raises(ValueError):
        e.frame[0, 0, 0] = 1
    moved = ctrl.step("RotateLeft").frame
    assert not np.array_equal(moved, frame_before)
    fresh = EmbeddedController(ctrl.scene.name, width=ctrl.width, height=ctrl.height, agentType="deterministic")
    fresh.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0, standing=True)
    assert np.array_equal(fresh.last_event.frame, frame_before)  # a re-render gives the same pixels


def test_invalid_calls_raise_as_ai2thor_and_failures_do_not(ctrl):
    """AI2-THOR's step raises ValueError for an invalid action, a missing or an invalid argument (the
    event keeps `errorCode`); a failed action only sets lastActionSuccess, unless raise_for_failure."""
    for call, code, words in [(dict(action="Fly"), "InvalidAction", "Invalid action: 'Fly'"),
                              (dict(action="MoveRight"), "InvalidAction", "Invalid action"),  # not a LoCoBot move
                              (dict(action="MoveAhead", moveMagnitude="far"), "InvalidArgument", "finite number"),
                              (dict(action="RotateLeft", dgrees=30), "InvalidArgument", "unknown parameter"),
                              (dict(action="TeleportFull", y=0.9, z=1.0), "MissingArguments", "'x'"),
                              (dict(action="RotateLeft", agentId=1), "InvalidArgument", "one agent")]:
        with pytest.raises(ValueError, match=words):
            ctrl.step(**call)
        m = ctrl.last_event.metadata
        assert not m["lastActionSuccess"] and m["errorCode"] == code, call
    e = ctrl.step("TeleportFull", x=-100.0, y=0.9, z=-100.0, rotation=0, horizon=0, standing=True)
    assert not e.metadata["lastActionSuccess"] and "not a valid agent position" in e.metadata["errorMessage"]
    assert e.metadata["errorCode"] == ""
    with pytest.raises(RuntimeError, match="not a valid agent position"):
        ctrl.step("TeleportFull", x=-100.0, y=0.9, z=-100.0, rotation=0, horizon=0, raise_for_failure=True)
    assert ctrl.step("Pass").metadata["errorCode"] == ""


def test_teleport_reports_the_y_it_was_given(ctrl):
    """The challenge's SPL compares positions exactly: a zero-length success must stay zero-length."""
    x, z = _open_spot(ctrl)
    y = 0.9009996652603149  # the dataset's initial y
    e = ctrl.step("TeleportFull", x=x, y=y, z=z, rotation=0, horizon=30, standing=True)
    assert e.metadata["agent"]["position"] == {"x": x, "y": y, "z": z} and e.metadata["agent"]["isStanding"]
    assert ctrl.step("RotateLeft").metadata["agent"]["position"]["y"] == y


def test_noise_only_when_stochastic():
    moves = {}
    for agent_type in ("deterministic", "stochastic"):
        c = EmbeddedController("Procedural_Train1", agentType=agent_type, width=32, height=32, seed=3)
        x, z = _open_spot(c)
        c.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0, standing=True)
        px, pz, _, _ = _pose(c.step("MoveAhead"))
        _, _, yaw, _ = _pose(c.step("RotateRight"))
        moves[agent_type] = (px - x, pz - z, yaw)
    assert moves["deterministic"] == (0.0, 0.25, 30.0)
    dx, dz, yaw = moves["stochastic"]
    assert dx != 0.0 and dz != 0.25 and yaw != 30.0
    assert abs(dx) < 0.03 and abs(dz - 0.25) < 0.03 and abs(yaw - 30) < 3


def test_same_seed_same_frames_and_poses():
    runs = []
    for _ in range(2):
        c = EmbeddedController("Procedural_Val2", width=48, height=48, seed=11)
        rng = np.random.default_rng(0)
        frames, poses = [], []
        for a in rng.choice(["MoveAhead", "RotateLeft", "RotateRight", "LookDown", "LookUp"], size=40):
            e = c.step(str(a))
            frames.append(e.frame)
            poses.append(_pose(e))
        runs.append((np.stack(frames), poses))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]
    other = EmbeddedController("Procedural_Val2", width=48, height=48, seed=12)
    rng = np.random.default_rng(0)
    poses = [_pose(other.step(str(a))) for a in rng.choice(["MoveAhead", "RotateLeft", "RotateRight", "LookDown", "LookUp"], size=40)]
    assert poses != runs[0][1]  # the seed drives the noise


def test_noise_from_a_seed_is_made_at_its_first_draw_and_is_the_seeds():
    """`set_noise_seed` makes no generator (~40 us of a reset); the one made at the first draw is
    `default_rng(seed)`'s, and a state taken before any draw continues exactly."""
    c = EmbeddedController("Procedural_Val2", width=32, height=32, seed=5)
    c.set_noise_seed(77)
    assert c._rng is None
    state = c.get_state()  # before any draw: the seed's generator, as it starts
    assert state["rng"] == np.random.default_rng(77).bit_generator.state
    first = [_pose(c.step(a)) for a in ("MoveAhead", "RotateLeft", "MoveAhead")]
    c.set_state(state)
    assert [_pose(c.step(a)) for a in ("MoveAhead", "RotateLeft", "MoveAhead")] == first
    c.set_state(state)
    c.set_noise_seed(77)  # the same start, the generator made afresh at the first draw
    assert c._rng is None
    assert [_pose(c.step(a)) for a in ("MoveAhead", "RotateLeft", "MoveAhead")] == first


def test_reachable_positions_on_grid(ctrl):
    e = ctrl.step("GetReachablePositions")
    pts = e.metadata["actionReturn"]
    assert len(pts) == ctrl.navigation.n_grid > 500
    xs = np.array([p["x"] for p in pts])
    zs = np.array([p["z"] for p in pts])
    assert np.allclose(xs / 0.25, np.round(xs / 0.25)) and np.allclose(zs / 0.25, np.round(zs / 0.25))
    assert all(p["y"] == pytest.approx(AGENT_HEIGHT) for p in pts)
    # every reachable position is a valid teleport target
    for p in pts[:: max(1, len(pts) // 25)]:
        assert ctrl.step("TeleportFull", x=p["x"], y=p["y"], z=p["z"], rotation=0, horizon=0,
                         standing=True).metadata["lastActionSuccess"]


def test_shortest_path_queries(ctrl):
    x, z = _open_spot(ctrl)
    ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0, standing=True)
    e = ctrl.step("GetShortestPath", objectType="Television")
    corners = e.metadata["actionReturn"]["corners"]
    assert e.metadata["lastActionSuccess"] and corners[0]["x"] == pytest.approx(x) and len(corners) >= 2
    length = sum(math.dist((a["x"], a["z"]), (b["x"], b["z"])) for a, b in zip(corners, corners[1:]))
    assert length == pytest.approx(ctrl.geodesic_distance("Television"), rel=0.06)
    tv = next(o for o in e.metadata["objects"] if o["objectType"] == "Television")
    by_id = ctrl.step("GetShortestPath", objectId=tv["objectId"]).metadata["actionReturn"]["corners"]
    assert len(by_id) >= 2
    target = corners[-1]
    e = ctrl.step("GetShortestPathToPoint", position={"x": x, "y": 0.0, "z": z}, target=target)
    assert e.metadata["actionReturn"]["corners"][-1]["x"] == pytest.approx(target["x"])
    assert not ctrl.step("GetShortestPath", objectType="Toaster").metadata["lastActionSuccess"]


def test_depth_frame():
    c = EmbeddedController("Procedural_Train1", width=64, height=48, renderDepthImage=True)
    e = c.step("Pass")
    assert e.depth_frame.shape == (48, 64) and e.depth_frame.dtype == np.float32
    assert np.isfinite(e.depth_frame).all() and 0.05 < e.depth_frame.min() and e.depth_frame.max() < 30


def test_any_frame_size_same_scene():
    small = EmbeddedController("Procedural_Train1", width=64, height=48).last_event.frame
    big = EmbeddedController("Procedural_Train1", width=640, height=480).last_event.frame
    assert big.shape == (480, 640, 3) and small.shape == (48, 64, 3)
    # the same view: the downsampled big frame matches the small one on most pixels
    down = big.reshape(48, 10, 64, 10, 3).mean(axis=(1, 3))
    assert np.mean(np.abs(down - small.astype(float)) < 25) > 0.8


def test_ai2thor_controller_keywords_are_accepted_and_kept():
    """What the RoboTHOR challenge and AllenAct pass to ai2thor.controller.Controller and reset."""
    kw = dict(commit_id="bad5bc2b250615cb766ffb45d455c211329af17e", platform="CloudRendering", x_display="0.0",
              headless=True, server_class=None, quality="Very Low", agentCount=1, renderInstanceSegmentation=False,
              width=64, height=48, visibilityDistance=1.0, agentMode="locobot", rotateStepDegrees=30.0)
    c = EmbeddedController(scene="Procedural_Train1", **kw)
    assert c.initialization_parameters["commit_id"] == kw["commit_id"]  # kept, as AI2-THOR keeps them
    c.initialization_parameters["robothorChallengeEpisodeId"] = "ep-1"  # the challenge writes into it
    assert c.last_event.frame.shape == (48, 64, 3)
    e = c.reset("Procedural_Train2", visibilityDistance=1.5)  # reset takes initialize keys too
    assert c.visibility_distance == 1.5 and e.metadata["sceneName"] == "Procedural_Train2"
    assert c.initialization_parameters["robothorChallengeEpisodeId"] == "ep-1"
    assert e.events == [e]  # one agent's events
    with pytest.raises(SimulatorError, match="agentCount must be 1"):
        EmbeddedController(agentCount=2)
    with pytest.raises(SimulatorError, match="renderInstanceSegmentation=True"):
        EmbeddedController(renderInstanceSegmentation=True)
    with pytest.raises(SimulatorError, match="unknown initialize key"):
        EmbeddedController(visibilityDistanse=1.0)  # a typo is still caught


def test_stop_agent_id_and_reachable_grid_size(ctrl):
    before = ctrl.last_event.metadata["agent"]["position"]
    e = ctrl.step(action="Stop")
    assert e.metadata["lastActionSuccess"] and e.metadata["agent"]["position"] == before  # a no-op that succeeds
    assert ctrl.step(action="RotateLeft", agentId=0).metadata["lastActionSuccess"]
    assert ctrl.step(action="GetReachablePositions", gridSize=0.25).metadata["actionReturn"]
    wrong = ctrl.step(action="GetReachablePositions", gridSize=0.5)
    assert not wrong.metadata["lastActionSuccess"] and "0.25" in wrong.metadata["errorMessage"]


def test_object_filter(ctrl):
    """SetObjectFilter lists only the given objects in the metadata (AllenAct sends it every task)."""
    every = ctrl.step(action="Pass").metadata["objects"]
    keep = [every[0]["objectId"], every[-1]["objectId"]]
    e = ctrl.step(action="SetObjectFilter", objectIds=keep)
    assert e.metadata["lastActionSuccess"] and [o["objectId"] for o in e.metadata["objects"]] == keep
    assert [o["objectId"] for o in ctrl.step(action="RotateLeft").metadata["objects"]] == keep  # it stays
    assert len(ctrl.step(action="ResetObjectFilter").metadata["objects"]) == len(every)
    with pytest.raises(ValueError, match="objectIds"):
        ctrl.step(action="SetObjectFilter", objectIds="nope")
    ctrl.step(action="SetObjectFilter", objectIds=keep)
    assert len(ctrl.reset().metadata["objects"]) == len(every)  # a reset starts unfiltered


def test_objectnav_expert_action_reaches_the_target():
    """AI2-THOR's ObjectNavExpertAction (AllenAct's expert): following it ends with the target in view."""
    c = EmbeddedController("Procedural_Val2", agentType="deterministic", width=48, height=48)
    reached = 0
    for target, (x, z) in zip(TARGET_TYPES[:4], c.navigation.reachable_positions()[::40]):
        c.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0, standing=True)
        for _ in range(200):
            e = c.step("ObjectNavExpertAction", objectType=target)
            assert e.metadata["lastActionSuccess"]
            if e.metadata["actionReturn"] is None:
                break
            assert e.metadata["actionReturn"] in ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown")
            c.step(e.metadata["actionReturn"])
        seen = any(o["visible"] and o["objectType"] == target for o in c.last_event.metadata["objects"])
        reached += seen
    assert reached >= 3
    assert not c.step("ObjectNavExpertAction", objectType="Toaster").metadata["lastActionSuccess"]
    with pytest.raises(ValueError, match="missing argument"):
        c.step("ObjectNavExpertAction")


def test_a_resets_event_is_made_when_read_as_any_event_at_its_pose():
    """A reset's Initialize event makes its metadata when first read (an env teleports at once):
    read after later events, it is what an event at the reset's pose gives; and the expert right
    after a reset, with that metadata unread, sees what is in view from there."""
    # seeing far, so that some scene's start pose has a target in view
    c = EmbeddedController("Procedural_Train1", agentType="deterministic", width=48, height=48, visibilityDistance=8.0)
    in_view = 0
    for scene in ("Procedural_Train1", "Procedural_Train2", "Procedural_Val1", "Procedural_Val2"):
        init = c.reset(scene)
        assert "metadata" not in vars(init)  # not made yet
        now = c.step("Pass")  # Pass keeps the pose
        c.step("RotateLeft")
        m, want = init.metadata, now.metadata
        assert m["lastAction"] == "Initialize" and want["lastAction"] == "Pass"
        assert {**m, "lastAction": "Pass"} == want
        assert np.array_equal(init.frame, now.frame)
        visible = sorted({o["objectType"] for o in want["objects"] if o["visible"]} & set(TARGET_TYPES))
        hidden = sorted(set(TARGET_TYPES) - {o["objectType"] for o in want["objects"] if o["visible"]})
        in_view += bool(visible)
        for target in visible[:1] + hidden[:1]:
            c.reset(scene)
            e = c.step("ObjectNavExpertAction", objectType=target)
            assert (e.metadata["actionReturn"] is None) == (target in visible), (scene, target)
    assert in_view  # some start sees a target: the expert's check above means something
    c.stop()


def test_randomize_materials_changes_the_looks_until_reset(ctrl):
    ctrl.reset()
    before = ctrl.step("Pass").frame.copy()
    e = ctrl.step("RandomizeMaterials")
    assert e.metadata["lastActionSuccess"] and not np.array_equal(e.frame, before)
    again = ctrl.step("RandomizeMaterials").frame
    assert not np.array_equal(again, e.frame)  # new colours each time
    assert np.array_equal(ctrl.reset().frame, before)  # a reset brings the scene's own materials back
    # AllenAct's keywords: renderImage on any action, force_action on a teleport
    assert ctrl.step("ResetObjectFilter", renderImage=False).metadata["lastActionSuccess"]
    i, j = np.argwhere(~ctrl.navigation.reachable)[len(ctrl.navigation.reachable) // 2]
    x, z = ctrl.scene.centre_of(i, j)
    assert not ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0).metadata["lastActionSuccess"]
    assert ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=0, horizon=0,
                     force_action=True).metadata["lastActionSuccess"]
    ctrl.reset()


def test_a_renderers_cached_frames_are_the_frames_it_draws_and_stay_within_its_budget():
    from objnav_data.sim.procedural import generate_scene
    from objnav_data.sim.render import Renderer

    scene = generate_scene("Procedural_Val2")
    x0, x1, z0, z1 = scene.bounds()
    rng = np.random.default_rng(5)
    poses = [(float(rng.uniform(x0, x1)), float(rng.uniform(z0, z1)), AGENT_HEIGHT,
              float(rng.choice([0.0, 30.0, 275.5])), float(rng.choice([-30.0, 0.0, 30.0]))) for _ in range(12)]
    frame_bytes = 32 * 40 * 3 + 32 * 40 * 4
    cached = Renderer(scene, 40, 32, 60.0, True, cache_bytes=5 * frame_bytes)
    fresh = Renderer(scene, 40, 32, 60.0, True, cache_bytes=0)
    for k in rng.integers(0, len(poses), 60).tolist() + list(range(len(poses))):
        rgb, depth = cached.render(*poses[k])
        want_rgb, want_depth = fresh.draw(*poses[k])
        assert np.array_equal(rgb, want_rgb) and np.array_equal(depth, want_depth)  # bit for bit, NaN-free depth
        assert not rgb.flags.writeable and not depth.flags.writeable
        assert cached.cached_frames <= 5
    # the five poses drawn last are the ones kept, handed out as they are; the least recent goes first
    assert cached.cached_frames == 5
    kept = {k: cached.render(*poses[k]) for k in range(11, 6, -1)}  # hits used last to first: 11 now the least recent
    assert all(cached.render(*poses[k]) is kept[k] for k in range(11, 6, -1))
    cached.render(*poses[0])  # a miss: pose 11, the least recently used (not the first drawn, 7), makes room
    assert cached.render(*poses[7]) is kept[7]
    again = cached.render(*poses[11])
    assert again is not kept[11] and np.array_equal(again[0], kept[11][0])  # drawn again, the same pixels
    # a budget below one frame keeps the last frame alone (a failed action's frame is not drawn again)
    tiny = Renderer(scene, 40, 32, 60.0, True, cache_bytes=0)
    a = tiny.render(*poses[0])
    assert tiny.render(*poses[0]) is a and tiny.cached_frames == 1
    b = tiny.render(*poses[1])
    assert tiny.cached_frames == 1 and tiny.render(*poses[1]) is b and tiny.render(*poses[0]) is not a


def test_a_pose_seen_again_hands_out_its_frame_again_until_the_cache_is_cleared():
    c = EmbeddedController("Procedural_Train1", agentType="deterministic", width=32, height=32)
    none = EmbeddedController("Procedural_Train1", agentType="deterministic", width=32, height=32, frame_cache_bytes=0)
    for ctrl in (c, none):
        ctrl.step("Pass")
    down = c.step("LookDown").frame
    c.step("LookUp").frame
    assert c.step("LookDown").frame is down  # the same pose: the cached frame, not drawn again
    c.step("LookUp").frame
    c.clear_frame_cache()
    again = c.step("LookDown").frame
    assert again is not down and np.array_equal(again, down)
    down = none.step("LookDown").frame  # a cache of 0 bytes keeps the last frame only
    assert none.step("Pass").frame is down
    none.step("LookUp").frame
    redrawn = none.step("LookDown").frame
    assert redrawn is not down and np.array_equal(redrawn, down)
    c.stop()
    none.stop()
