"""RND and NGU: running statistics, normalisation, alpha, the learner path, checkpoints."""

import numpy as np
import pytest
import torch

from objnav_data.env.rewards import intrinsic_inputs, intrinsic_reward, reward_config, RewardInputs
from objnav_train.rnd import RND, IntrinsicNormalizer, NGUAlpha, RunningMeanStd


def test_running_mean_std_matches_numpy():
    rng = np.random.default_rng(0)
    chunks = [rng.normal(3, 2, size=n) for n in (5, 17, 1, 40)]
    rms = RunningMeanStd()
    for c in chunks:
        rms.update(c)
    allx = np.concatenate(chunks)
    assert rms.mean == pytest.approx(allx.mean(), rel=1e-4) and rms.var == pytest.approx(allx.var(), rel=1e-3)


def test_intrinsic_normalisation_hand_computed():
    norm = IntrinsicNormalizer(1, gamma=0.5)
    rewards = [1.0, 2.0, 3.0]
    got = [norm(np.array([r]), np.array([False]))[0] for r in rewards]
    returns = [1.0, 0.5 * 1.0 + 2.0, 0.5 * 2.5 + 3.0]  # 1, 2.5, 4.25
    want = []
    for k, r in enumerate(rewards):
        seen = np.array(returns[: k + 1])
        # the prior (mean 0, var 1, count 1e-4) barely weighs in
        want.append(r / np.sqrt(seen.var() + (seen.mean() ** 2) * 1e-4 / (k + 1) + 1e-4 / (k + 1)))
    assert got == pytest.approx(want, rel=1e-3)
    norm(np.array([5.0]), np.array([True]))
    assert norm.returns[0] == 0.0  # the discounted return restarts after an episode ends


def test_ngu_alpha_and_clipping_through_the_hook():
    ngu = NGUAlpha()
    errs = np.array([0.1, 0.2, 0.3, 0.4, 5.0])
    alpha = ngu(errs)
    assert alpha == pytest.approx(1 + (errs - ngu.stats.mean) / (ngu.stats.std + 1e-8))
    cfg = reward_config("ngu-till-seen")
    inputs = intrinsic_inputs(cfg, RewardInputs(3, False, False, False, 2, False, 100))
    rewards = [intrinsic_reward(cfg, inputs, e, a) for e, a in zip(errs, alpha)]
    r_count = 5 / (2 * 100)
    assert min(rewards) == pytest.approx(r_count * 1.0)  # below-average novelty is clipped to alpha 1
    assert max(rewards) <= r_count * 5.0 + 1e-12


def test_rnd_predictor_learns_the_target():
    torch.manual_seed(0)
    rnd = RND(32)
    feats = torch.randn(16, 32, 7, 7)
    opt = torch.optim.Adam(rnd.predictor.parameters(), lr=1e-3)
    first = rnd.error(feats).mean().item()
    for _ in range(100):
        loss = rnd.error(feats).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert rnd.error(feats).mean().item() < 0.2 * first
    assert all(p.grad is None for p in rnd.target.parameters())  # the target stays random


@pytest.mark.parametrize("scheme", ["rnd-till-seen", "ngu-till-seen"])
def test_learner_path_and_checkpoint_round_trip(tmp_path, scheme):
    from objnav_data.env import EnvConfig
    from objnav_train import checkpoint
    from objnav_train.config import TrainConfig
    from objnav_train.ppo import PPOConfig
    from objnav_train.rnd import RND, IntrinsicRewards
    from objnav_train.run import train

    env = EnvConfig(width=32, height=32, procedural_scenes=1, episodes_per_scene=12, max_steps=30,
                    reward=reward_config(scheme))
    cfg = TrainConfig(out=str(tmp_path / scheme), steps=64, workers=2, rollout=16, checkpoint_every=1,
                      val_episodes=2, env=env, ppo=PPOConfig(num_minibatches=2))
    rows = train(cfg, log=lambda *_: None)["rows"]
    assert all("loss_rnd" in r and np.isfinite(r["loss_rnd"]) for r in rows)
    state = checkpoint.load(tmp_path / scheme / "checkpoints" / "latest.pt", "test")
    assert state["model"]["value_heads"] == 2 and state["agent"]["value.weight"].shape[0] == 2
    if scheme == "ngu-till-seen":
        assert state["ngu_alpha"]["count"] > 1 and state["intrinsic_normalizer"] is None
    else:
        assert state["intrinsic_normalizer"]["stats"]["count"] > 1 and state["ngu_alpha"] is None
    again = IntrinsicRewards(env.reward, RND(32), 2, cfg.ppo.gamma_intrinsic)
    again.load_state_dict(state)
    restored = again.state_dict()
    for key in ("intrinsic_normalizer", "ngu_alpha"):
        if state[key] is not None:
            assert restored[key].keys() == state[key].keys()
    fresh = RND(32).state_dict()
    assert any(not torch.equal(fresh[k], v) for k, v in state["rnd"].items() if k.startswith("predictor"))
