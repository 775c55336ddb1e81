"""The in-process vector env (BatchedVectorEnv): gymnasium's vector contract, SAME_STEP autoreset,
and the same episodes as its envs stepped one by one; exact resume of training on it."""

import numpy as np
import pytest
import torch

from objnav_data.env import EnvConfig, make_env
from objnav_data.env.objectnav_env import episode_set_for
from objnav_data.env.vector import BatchedVectorEnv, batch_infos, make_vector_env
from objnav_data.errors import ObjnavError

CFG = EnvConfig(split="val", width=32, height=32, procedural_scenes=2, episodes_per_scene=12, max_steps=12)


def _actions(rng, n):
    return rng.choice(6, size=n, p=[0.5, 0.15, 0.15, 0.05, 0.05, 0.1])


def test_vector_contract_and_same_step_autoreset():
    env = make_vector_env(CFG, 3)
    assert isinstance(env, BatchedVectorEnv) and env.num_envs == 3
    assert env.metadata["autoreset_mode"].name == "SAME_STEP"
    obs, infos = env.reset(seed=[1, 2, 3])
    assert env.observation_space.contains(obs) and obs["rgb"].shape == (3, 32, 32, 3)
    assert infos["_episode_start"].all() and len(infos["episode_start"]) == 3
    again, _ = make_vector_env(CFG, 3).reset(seed=[1, 2, 3])
    assert np.array_equal(again["rgb"], obs["rgb"]) and np.array_equal(again["goal"], obs["goal"])
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(40):
        obs, reward, term, trunc, infos = env.step(_actions(rng, 3))
        assert env.observation_space.contains(obs) and reward.shape == term.shape == trunc.shape == (3,)
        done = term | trunc
        if done.any():
            ended += int(done.sum())
            assert np.array_equal(infos["_final_obs"], done) and np.array_equal(infos["_final_info"], done)
            for i in np.flatnonzero(done):
                assert env.single_observation_space.contains(infos["final_obs"][i])
                assert infos["final_info"]["episode_end"][i].episode_length == infos["final_info"]["step"][i]
                assert infos["episode_start"][i] is not None and infos["step"][i] == 0  # the next episode began
        else:
            assert "final_obs" not in infos
    assert ended > 3
    steps = [e.t for e in env.envs]
    for bad in (np.zeros(2, int), np.zeros(4, int), np.array([0, 1, 9]), np.zeros(3), np.zeros((3, 1), int)):
        with pytest.raises(ObjnavError, match=r"need one integer from 0 to 5 for each of the 3 envs"):
            env.step(bad)
    assert [e.t for e in env.envs] == steps  # checked before any env moved
    env.close()


def test_batched_episodes_equal_the_envs_stepped_one_by_one():
    n, steps = 3, 30
    batched = make_vector_env(CFG, n)
    obs, _ = batched.reset(seed=[5, 6, 7])
    rng = np.random.default_rng(1)
    actions = [_actions(rng, n) for _ in range(steps)]
    got = [[obs["rgb"][i].copy()] for i in range(n)]
    rewards = [[] for _ in range(n)]
    for a in actions:
        obs, r, term, trunc, infos = batched.step(a)
        for i in range(n):
            ended = term[i] or trunc[i]
            got[i].append((infos["final_obs"][i]["rgb"] if ended else obs["rgb"][i]).copy())
            rewards[i].append(r[i])
            if ended:
                got[i].append(obs["rgb"][i].copy())
    episodes = episode_set_for(CFG)
    for i in range(n):  # the same env alone, same seed, same actions, resetting where it ended
        from dataclasses import replace

        env = make_env(replace(CFG, seed=CFG.seed + 1000 * i), episodes=episodes)
        o, _ = env.reset(seed=5 + i)
        frames, rs = [o["rgb"].copy()], []
        for a in actions:
            o, r, term, trunc, _ = env.step(a[i])
            frames.append(o["rgb"].copy())
            rs.append(r)
            if term or trunc:
                o, _ = env.reset()
                frames.append(o["rgb"].copy())
        assert len(frames) == len(got[i]) and all(np.array_equal(a, b) for a, b in zip(frames, got[i]))
        assert rs == rewards[i]


def test_batch_infos_masks_and_types():
    out = batch_infos([{"a": 1, "b": {"c": 2.0}}, None, {"a": 3, "d": "x"}])
    assert out["a"].tolist() == [1, 0, 3] and out["_a"].tolist() == [True, False, True]
    assert out["b"]["c"].dtype == float and out["b"]["_c"].tolist() == [True, False, False]
    assert out["d"].dtype == object and out["d"][2] == "x" and out["_d"].tolist() == [False, False, True]
    mixed = batch_infos([{"p": (1.0, 2.0, 3.0), "n": 1, "f": True}, {"p": (4.0, 5.0, 6.0), "n": 2.0, "f": False}])
    assert mixed["p"].shape == (2,) and mixed["p"][1] == (4.0, 5.0, 6.0)  # a tuple is one object, not a row
    assert mixed["n"].dtype == object and mixed["n"].tolist() == [1, 2.0]  # an int and a float: as they are
    assert mixed["f"].dtype == bool and mixed["f"].tolist() == [True, False]
    some = batch_infos([None, {"p": (1.0, 2.0, 3.0), "l": [1, 2], "b": True}, None, {"b": False}])  # a few envs
    assert some["p"].shape == (4,) and some["p"][1] == (1.0, 2.0, 3.0) and some["p"][3] is None
    assert some["l"][1] == [1, 2] and some["_l"].tolist() == [False, True, False, False]
    assert some["b"].dtype == bool and some["b"].tolist() == [False, True, False, False]
    assert some["_b"].tolist() == [False, True, False, True]


def test_env_infos_give_back_the_infos_that_were_batched():
    from objnav_train.vector_info import env_infos

    envs = [make_env(CFG, seed=k) for k in range(4)]
    infos = [env.reset(seed=k)[1] for k, env in enumerate(envs)]  # the start's keys
    rng = np.random.default_rng(3)
    mixed = 0
    for _ in range(30):  # step infos, some with an episode's end keys, mixed with reset infos
        for k, env in enumerate(envs):
            _, _, term, trunc, info = env.step(int(rng.choice(6, p=[0.3, 0.1, 0.1, 0.0, 0.0, 0.5])))  # Stop: half
            if term or trunc:  # the end's info (its metrics) or the next episode's start
                start = env.reset()[1]
                info = info if rng.random() < 0.5 else start
            infos[k] = info
        batched = batch_infos(infos + [None])  # and an env without an info
        mixed += "_episode_end" in batched and "_episode_start" in batched
        for rows in ([0, 1, 2, 3], [3, 1], [2]):
            got = env_infos(batched, rows)
            assert got == [infos[i] for i in rows]  # numbers come back as Python numbers, records as they were
            assert all(type(g[k]) is type(infos[i][k]) for g, i in zip(got, rows) for k in g)
        assert env_infos(batched, [4]) == [{}]
    assert mixed  # some steps held an end and a start, each in some envs' infos only


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_resume_on_the_in_process_path_is_exact(tmp_path, precision):
    from objnav_train.config import TrainConfig
    from objnav_train.models import model_config
    from objnav_train.ppo import PPOConfig
    from objnav_train.run import train

    env = EnvConfig(width=32, height=32, procedural_scenes=1, episodes_per_scene=12, max_steps=20)
    cfg = TrainConfig(out=str(tmp_path / "a"), workers=4, rollout=8, steps=4 * 8 * 4, checkpoint_every=1,
                      val_episodes=1, env=env, ppo=PPOConfig(num_minibatches=2, seq_len=4),
                      model=model_config("cnn", precision=precision))
    assert cfg.vector == "in_process"
    quiet = dict(log=lambda *_: None)
    train(cfg, **quiet)
    from dataclasses import replace

    half = replace(cfg, out=str(tmp_path / "b"))
    train(half, until_update=2, **quiet)
    train(half, resume=True, **quiet)
    a = torch.load(tmp_path / "a" / "checkpoints" / "latest.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "checkpoints" / "latest.pt", weights_only=False)
    assert a["update"] == b["update"] == 4
    for k in a["agent"]:
        assert torch.equal(a["agent"][k], b["agent"][k]), k
    assert [s["t"] for s in a["env_states"]] == [s["t"] for s in b["env_states"]]
