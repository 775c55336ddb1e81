"""ObjectNavEnv on the embedded simulator: gymnasium contract, vector env, datasets, experts."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from objnav_data.cli.main import main
from objnav_data.env import EnvConfig, EnvFactory, make_env, register_envs, spl
from objnav_data.env.backends import make_controller
from objnav_data.errors import ObjnavError
from objnav_data.env.policies import ExpertPolicy, RandomPolicy, run_episode
from objnav_data.env.backends import ThorUnavailable

SMALL = dict(split="val", procedural_scenes=2, episodes_per_scene=12, width=48, height=48)


def test_check_env_passes():
    env = make_env(**SMALL, depth=True)
    check_env(env, skip_render_check=True)
    assert env.observation_space["depth"].shape == (48, 48, 1)


def test_stable_baselines3_checks_and_trains_on_the_env(recwarn, monkeypatch, tmp_path):
    """Stable-Baselines3, a client the project did not write: its env checker passes without a
    warning (with depth, two, on one thing: its frames are metres as float32, as AI2-THOR's, where
    SB3's CNN wants uint8 images in [0, 255]), and its PPO (MultiInputPolicy: a CNN on the frames, the goal one-hot)
    collects and updates on the env; its Monitor's returns and lengths are the env's EpisodeEnds'."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))  # its logger's folder, else a new /tmp/SB3-* a run

    def sb3_warnings(depth: bool) -> list[str]:
        recwarn.clear()
        sb3_check_env(make_env(**{**SMALL, "width": 64, "height": 64}, depth=depth), warn=True)
        return [str(w.message) for w in recwarn if "stable_baselines3" in w.filename]

    assert sb3_warnings(False) == []
    with_depth = sb3_warnings(True)
    assert [m.split(" is an image but ")[1][:30] for m in with_depth] == ["its `dtype` is (float32) where",
                                                                          "the upper and lower bounds are"]

    class Ends(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.ends: list[tuple[dict, object]] = []

        def _on_step(self) -> bool:
            self.ends += [(i["episode"], i["episode_end"]) for i in self.locals["infos"] if "episode" in i]
            return True

    ends = Ends()
    model = PPO("MultiInputPolicy", make_env(**{**SMALL, "width": 64, "height": 64}), n_steps=64, batch_size=32,
                n_epochs=1, seed=0, device="cpu")
    model.learn(128, callback=ends)
    assert model.num_timesteps == 128 and ends.ends  # a fresh policy Stops within a few steps
    for monitor, end in ends.ends:
        assert monitor["l"] == end.episode_length and monitor["r"] == pytest.approx(end.return_total, abs=1e-5)


def test_observations_at_a_pose_seen_before_are_the_callers_own():
    """The simulator hands a pose's frame out again (its renderer's cache, a failed action): the env's
    observations are copies, so one kept by the caller is never another call's."""
    env = make_env(**SMALL, agent_type="deterministic")
    first, _ = env.reset(options={"episode_index": 3})
    again, _ = env.reset(options={"episode_index": 3})  # the same start pose
    assert np.array_equal(first["rgb"], again["rgb"]) and not np.shares_memory(first["rgb"], again["rgb"])
    looks = [env.step(env.config.action_names.index("LookUp"))[0] for _ in range(4)]  # the last ones at the limit
    a, b = looks[-1]["rgb"], looks[-2]["rgb"]
    assert np.array_equal(a, b) and not np.shares_memory(a, b)
    looks[-1]["rgb"][:] = 0  # the caller's to change
    assert not np.array_equal(env.render(), looks[-1]["rgb"])


def test_registered_ids_and_gym_make():
    import subprocess
    import sys

    # importing registers nothing: registration is the explicit call
    code = "import gymnasium as gym, objnav_data.env; print('ObjNav/Embedded-v0' in gym.registry)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"
    assert register_envs() == ("ObjNav/Embedded-v0", "ObjNav/RoboTHOR-v0") == register_envs()  # idempotent
    env = gym.make("ObjNav/Embedded-v0", **SMALL)
    assert "PassiveEnvChecker" in str(env)  # gymnasium's env checker stays on
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (48, 48, 3) and info["scene"].startswith("Procedural_Val")
    for action in (0, 1, 2):  # moves and turns (no Stop): the episode goes on
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs) and not terminated
    assert "ObjNav/RoboTHOR-v0" in gym.registry


def test_async_vector_env_two_workers():
    config = EnvConfig(**SMALL, max_steps=10)
    vec = gym.vector.AsyncVectorEnv([EnvFactory(config, worker=k) for k in range(2)])
    try:
        obs, infos = vec.reset(seed=0)
        assert obs["rgb"].shape == (2, 48, 48, 3)
        ends = 0
        for _ in range(25):
            obs, rewards, terminated, truncated, infos = vec.step(np.array([0, 1]))
            ends += int(np.sum(terminated | truncated))
        assert rewards.shape == (2,) and ends >= 4  # both workers truncated at 10 steps, twice
    finally:
        vec.close()


def test_four_action_variant_fixes_horizon():
    env = make_env(**SMALL, n_actions=4)
    assert env.action_space.n == 4
    _, info = env.reset(seed=0)
    assert info["horizon"] == 0.0
    for a in (1, 0, 2, 0):
        _, _, _, _, info = env.step(a)
        assert info["horizon"] == 0.0


def test_same_seed_same_episode_and_noise():
    env = make_env(**SMALL)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=42)
        frames = [obs["rgb"]]
        for a in (0, 0, 1, 0, 2, 0):
            frames.append(env.step(a)[0]["rgb"])
        runs.append((info["episode_id"], info["noise_seed"], np.stack(frames)))
    assert runs[0][0] == runs[1][0] and runs[0][1] == runs[1][1] and np.array_equal(runs[0][2], runs[1][2])


def test_dataset_directory_filters_and_sequential_order(tmp_path):
    main(["generate", "--scenes", "2", "--episodes-per-scene", "12", "--splits", "train", "--out", str(tmp_path)])
    env = make_env(dataset_dir=str(tmp_path), split="train", targets=("Mug", "Vase"), order="sequential",
                   width=32, height=32)
    assert len(env.episodes) == 4 and {e.object_type for e in env.episodes.episodes} == {"Mug", "Vase"}
    ids = [env.reset()[1]["episode_id"] for _ in range(5)]
    assert ids[:4] == [e.id for e in env.episodes.episodes] and ids[4] == ids[0]
    hard = make_env(dataset_dir=str(tmp_path), split="train", difficulties=("hard",), width=32, height=32)
    assert set(hard.episodes.difficulty) == {"hard"}
    with pytest.raises(ObjnavError, match="no episode matches"):
        make_env(dataset_dir=str(tmp_path), split="train", scenes=("Procedural_Train9",), width=32, height=32)


def test_real_robothor_episodes_on_embedded_backend(robothor_dir):
    env = make_env(dataset_dir=str(robothor_dir), split="val", scenes=("FloorPlan_Val2_2",), width=48, height=48,
                   order="sequential")
    assert len(env.episodes) == 120
    obs, info = env.reset()
    assert info["scene"] == "FloorPlan_Val2_2" and info["difficulty"] in ("easy", "medium", "hard")
    assert info["shortest_path_length"] == env.episodes.episodes[0].shortest_path_length
    results = [run_episode(env, ExpertPolicy(), options={"episode_index": k, "noise_seed": k})  # seeded: repeatable
               for k in range(0, 120, 15)]
    assert np.mean([r["success"] for r in results]) >= 0.75


def test_target_lookup_kept_per_scene_agrees_with_a_scan_of_the_objects(robothor_dir):
    """The target's objects are found once per scene and target type; visibility and the targets
    an episode records stay those of a full scan, across scenes and types and after the objects'
    list changes its order."""
    env = make_env(dataset_dir=str(robothor_dir), split="val", scenes=("FloorPlan_Val1_1", "FloorPlan_Val2_2"),
                   width=32, height=32, order="sequential")
    picks = list(range(0, len(env.episodes), 37))
    assert len({(env.episodes.episodes[k].scene, env.episodes.episodes[k].object_type) for k in picks}) >= 4

    def scan(objects, target):
        return [o for o in objects if o["objectType"] == target]

    seen_some = 0
    for k in picks + picks[:3]:  # a second visit finds its lookup kept
        _, info = env.reset(options={"episode_index": k, "noise_seed": k})
        target = env.episode.object_type
        want = scan(env.last_event.metadata["objects"], target)
        assert [t.object_id for t in info["episode_start"].targets] == [o["objectId"] for o in want]
        expert = ExpertPolicy()  # walks to the target: both answers get judged
        for _ in range(40):
            _, _, term, trunc, info = env.step(expert(env))
            objects = env.last_event.metadata["objects"]
            assert info["target_visible"] == any(o["visible"] for o in scan(objects, target))
            seen_some += info["target_visible"]
            if term or trunc:
                break
    assert seen_some > 0  # visible and not visible both judged
    # the objects' list reordered (as another backend might give it): found again, not misread
    ev = env.last_event
    ev.metadata["objects"] = objects = ev.metadata["objects"][::-1]
    assert env.target_visible() == any(o["visible"] for o in scan(objects, target))
    assert env._target_idx == [i for i, o in enumerate(objects) if o["objectType"] == target]
    assert [t.object_id for t in env.episode_start().targets] == [o["objectId"] for o in scan(
        env._start_objects, target)]


def test_expert_succeeds_random_does_not():
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=48, height=48, order="sequential")
    expert = [run_episode(env, ExpertPolicy(), options={"noise_seed": k}) for k in range(len(env.episodes))]
    success = np.mean([r["success"] for r in expert])
    assert success >= 0.95 and np.mean([r["spl"] for r in expert]) > 0.8
    random = [run_episode(env, RandomPolicy(seed=1), options={"noise_seed": k}) for k in range(len(env.episodes))]
    assert np.mean([r["success"] for r in random]) <= 0.1


def test_expert_does_not_pace_between_two_cells():
    """Four episodes where the expert used to walk back and forth between two cells beside a wall
    (SPL 0.38-0.54, up to 448 steps; the noise seeds are those of a 200-episode recording), and
    none of its moves ends where the move before began."""
    env = make_env(split="val", procedural_scenes=8, episodes_per_scene=24, width=64, height=64, max_steps=500)
    cases = {"Procedural_Val5_HousePlant_1": 123782980, "Procedural_Val5_Television_1": 1671110977,
             "Procedural_Val4_Laptop_0": 959577519, "Procedural_Val4_SprayBottle_1": 1764109120}
    for episode_id, noise_seed in cases.items():
        obs, info = env.reset(options={"episode_id": episode_id, "noise_seed": noise_seed})
        policy, moves, done = ExpertPolicy(), [], False
        while not done:
            before = info["position"]
            obs, _, term, trunc, info = env.step(a := policy(env))
            done = term or trunc
            if env.action_names[a] == "MoveAhead" and info["last_action_success"]:
                moves.append((before, info["position"]))
        back = [k for k in range(1, len(moves)) if np.hypot(moves[k][1][0] - moves[k - 1][0][0],
                                                             moves[k][1][2] - moves[k - 1][0][2]) < 0.1]
        assert info["success"] and info["spl"] > 0.7 and not back, (episode_id, info["spl"], info["step"], back[:5])


def test_spl_edge_cases():
    assert spl(True, 2.0, 4.0) == 0.5 and spl(True, 2.0, 1.0) == 1.0 and spl(False, 2.0, 2.0) == 0.0
    assert spl(True, 0.0, 0.0) == 1.0 and spl(True, 0.0, 0.25) == 0.0 and spl(True, None, 1.0) == 0.0


def test_thor_backend_fails_at_once_naming_embedded():
    with pytest.raises(ThorUnavailable, match="--sim embedded"):
        make_controller("thor", width=64, height=64)


def test_bad_env_options_are_clear():
    with pytest.raises(ObjnavError, match="n_actions: must be 6 or 4, got 5"):
        EnvConfig(n_actions=5)
    with pytest.raises(ObjnavError, match="widht: unknown key; known: sim, dataset_dir"):
        make_env(widht=32)
    with pytest.raises(ObjnavError, match="unknown target type"):
        make_env(**SMALL, targets=("Banana",))


def test_actions_outside_the_space_and_bad_reset_options_are_refused():
    env = make_env(**SMALL)
    env.reset(seed=0)
    for bad in (6, -1, 2.5, "MoveAhead", None, np.array([1])):  # -1 used to be Stop, 2.5 MoveAhead's neighbour
        with pytest.raises(ObjnavError, match=r"is not in Discrete\(6\): give an integer from 0 to 5"):
            env.step(bad)
    assert env.t == 0  # nothing was taken
    for action in (np.int64(1), np.array(2), 3):  # what vector envs and users pass
        env.step(action)
    assert env.t == 3
    with pytest.raises(ObjnavError, match="episode_index='x': must be a whole number"):
        env.reset(options={"episode_index": "x"})
    with pytest.raises(ObjnavError, match="noise_seed=-5: must be a whole number of at least 0"):
        env.reset(options={"noise_seed": -5})


def test_a_difficulty_filter_on_the_test_split_says_why_nothing_matches(robothor_dir):
    from objnav_data.env.episode_set import EpisodeFilter, dataset_episode_set

    with pytest.raises(ObjnavError, match="carry no shortest path lengths .* leave the difficulty filter out"):
        dataset_episode_set(robothor_dir, "test", EpisodeFilter(difficulties=("hard",)))
