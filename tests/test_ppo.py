"""PPO maths against known answers, the schedule, and sequence minibatches."""

import numpy as np
import pytest
import torch

from objnav_train.ppo import PPOConfig, gae, linear_lr, ppo_losses, sequence_minibatches, two_stream_advantages


def test_gae_hand_computed():
    r = torch.tensor([[1.0], [0.0], [2.0]])
    v = torch.tensor([[0.5], [0.4], [0.3]])
    d = torch.tensor([[0.0], [0.0], [0.0]])
    last = torch.tensor([0.2])
    g, lam = 0.9, 0.8
    d2 = 2.0 + g * 0.2 - 0.3
    d1 = 0.0 + g * 0.3 - 0.4
    d0 = 1.0 + g * 0.4 - 0.5
    a2 = d2
    a1 = d1 + g * lam * a2
    a0 = d0 + g * lam * a1
    adv, ret = gae(r, v, d, last, g, lam)
    assert adv[:, 0].tolist() == pytest.approx([a0, a1, a2])
    assert ret[:, 0].tolist() == pytest.approx([a0 + 0.5, a1 + 0.4, a2 + 0.3])


def test_gae_stops_at_episode_end():
    r = torch.tensor([[1.0], [5.0]])
    v = torch.tensor([[0.0], [0.0]])
    d = torch.tensor([[1.0], [0.0]])  # the episode ended with action 0
    adv, _ = gae(r, v, d, torch.tensor([100.0]), 0.99, 0.95)
    assert adv[0, 0].item() == pytest.approx(1.0)  # nothing from the next episode leaks back
    assert adv[1, 0].item() == pytest.approx(5.0 + 0.99 * 100.0)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.99])
@pytest.mark.parametrize("lam", [0.0, 0.95, 1.0])
def test_gae_against_closed_forms(gamma, lam):
    rng = np.random.default_rng(0)
    T, N = 12, 3
    r = torch.tensor(rng.normal(size=(T, N)), dtype=torch.float64)
    v = torch.tensor(rng.normal(size=(T, N)), dtype=torch.float64)
    last = torch.tensor(rng.normal(size=N), dtype=torch.float64)
    d = torch.zeros(T, N, dtype=torch.float64)
    adv, _ = gae(r, v, d, last, gamma, lam)
    v_next = torch.cat([v[1:], last[None]])
    td = r + gamma * v_next - v
    # sum_k (gamma lam)^k td[t+k], computed directly
    want = torch.stack([sum((gamma * lam) ** k * td[t + k] for k in range(T - t)) for t in range(T)])
    assert torch.allclose(adv, want)


def test_two_stream_advantages_combine_with_betas():
    cfg = PPOConfig(beta_extrinsic=1.0, beta_intrinsic=0.1, gamma=0.99, gamma_intrinsic=0.9)
    re, ri = torch.ones(4, 1), torch.full((4, 1), 2.0)
    z = torch.zeros(4, 1)
    a, ret_e, ret_i = two_stream_advantages(re, ri, z, z, z, torch.zeros(1), torch.zeros(1), cfg)
    ae, _ = gae(re, z, z, torch.zeros(1), 0.99, cfg.gae_lambda)
    ai, _ = gae(ri, z, z, torch.zeros(1), 0.9, cfg.gae_lambda)
    assert torch.allclose(a, ae + 0.1 * ai) and torch.allclose(ret_i, ai)


def test_clipped_surrogate_and_value_clipping():
    cfg = PPOConfig(clip=0.1, value_clip=0.1, value_coef=0.5, entropy_coef=0.0)
    old = torch.zeros(4)
    new = torch.log(torch.tensor([0.5, 1.05, 1.5, 1.5]))  # ratios
    adv = torch.tensor([1.0, 1.0, 1.0, -1.0])
    new.requires_grad_(True)
    out = ppo_losses(new, old, adv, torch.zeros(4), torch.zeros(4), torch.zeros(4), torch.zeros(4), cfg)
    # per sample: max(-A r, -A clip(r)): [-0.5, -1.05, -1.1, 1.5]
    assert out["policy"].item() == pytest.approx(np.mean([-0.5, -1.05, -1.1, 1.5]))
    out["policy"].backward()
    assert new.grad[2].item() == 0.0  # clipped: ratio 1.5 > 1.1 with A > 0 gives no gradient
    assert new.grad[0].item() != 0.0 and new.grad[3].item() != 0.0
    vals = ppo_losses(old, old, adv, torch.tensor([1.0]), torch.tensor([0.0]), torch.tensor([2.0]), torch.zeros(1), cfg)
    # clipped prediction 0.1: max((1-2)^2, (0.1-2)^2) / 2
    assert vals["value"].item() == pytest.approx(0.5 * 1.9 ** 2)


def test_linear_lr_schedule():
    assert linear_lr(0, 100, 3e-4, 3e-6) == pytest.approx(3e-4)
    assert linear_lr(99, 100, 3e-4, 3e-6) == pytest.approx(3e-6)
    assert linear_lr(50, 101, 3e-4, 3e-6) == pytest.approx((3e-4 + 3e-6) / 2)
    assert linear_lr(0, 1, 3e-4, 3e-6) == 3e-4


def test_sequence_minibatches_cover_every_sequence_once():
    rng = np.random.default_rng(0)
    batches = sequence_minibatches(32, 4, 8, 4, rng)
    seqs = [s for b in batches for s in b]
    assert sorted(seqs) == sorted((e, s) for e in range(4) for s in (0, 8, 16, 24))
    assert len(batches) == 4 and all(len(b) == 4 for b in batches)
    with pytest.raises(ValueError, match="multiple"):
        sequence_minibatches(30, 2, 8, 2, rng)


def test_take_rows_gathers_what_two_index_tensors_gather():
    from objnav_train.learner import take_rows

    g = torch.Generator().manual_seed(0)
    T, N, seq = 16, 5, 4
    rgb = torch.randint(0, 256, (T, N, 6, 7, 3), dtype=torch.uint8, generator=g)
    goal = torch.randint(0, 12, (T, N), generator=g)
    for minibatch in sequence_minibatches(T, N, seq, 3, np.random.default_rng(1)):
        envs = torch.tensor([e for e, _ in minibatch])
        starts = torch.tensor([s for _, s in minibatch])
        steps = starts.view(1, -1) + torch.arange(seq).view(-1, 1)
        cols = envs.view(1, -1).expand(seq, -1)
        rows = (steps * N + cols).reshape(-1)
        for v in (rgb, goal, rgb.float().permute(1, 0, 2, 3, 4).contiguous().permute(1, 0, 2, 3, 4)):  # not contiguous
            got = take_rows(v, rows, steps.shape)
            assert got.dtype == v.dtype and torch.equal(got, v[steps, cols])
