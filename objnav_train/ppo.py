"""PPO pieces as pure functions (spec section 4): GAE, two-stream advantages, the clipped loss,
the linear learning-rate schedule and sequence minibatches for the recurrent policy.

Conventions, all tensors shaped (T, N) over T rollout steps and N environments:
`dones[t]` is 1 when the episode ended with action t (Stop or the step limit; the step limit is
not bootstrapped, as in AllenAct's RoboTHOR tasks), `values[t]` is V(s_t), `last_value` V(s_T).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from objnav_data.typed_config import check


@dataclass(frozen=True)
class PPOConfig:
    lr: float = 3e-4
    lr_end: float = 3e-6
    gamma: float = 0.99
    gae_lambda: float = 0.95
    epochs: int = 4
    value_coef: float = 0.5
    entropy_coef: float = 0.01
    clip: float = 0.1
    value_clip: float = 0.1
    max_grad_norm: float = 0.5
    num_minibatches: int = 16  # batch 8192 / minibatch 512 in the study
    seq_len: int = 0  # steps per training sequence; 0 (or more than the rollout): an env's whole rollout
    normalize_advantages: bool = False  # on for the baseline, off for the proposed agents
    gamma_intrinsic: float = 0.99
    beta_extrinsic: float = 1.0
    beta_intrinsic: float = 0.1
    critic_warmup: int = 0  # first updates that train only the value head(s), the actor frozen (PIRLNav)

    def __post_init__(self) -> None:
        for name in ("lr", "clip", "value_clip", "max_grad_norm"):
            check(getattr(self, name) > 0, name, f"must be positive, got {getattr(self, name)!r}")
        check(self.clip <= 1, "clip", f"is PPO's ratio clip: must be at most 1 (the study: 0.1), got {self.clip!r}")
        check(self.lr < 1, "lr", f"must be below 1 (the study: 3e-4), got {self.lr!r}")
        for name in ("lr_end", "value_coef", "entropy_coef", "beta_extrinsic", "beta_intrinsic"):
            check(getattr(self, name) >= 0, name, f"must be 0 or more, got {getattr(self, name)!r}")
        for name in ("gamma", "gamma_intrinsic", "gae_lambda"):
            check(0 <= getattr(self, name) <= 1, name, f"must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("epochs", "num_minibatches"):
            check(getattr(self, name) >= 1, name, f"must be at least 1, got {getattr(self, name)!r}")
        for name in ("seq_len", "critic_warmup"):
            check(getattr(self, name) >= 0, name, f"must be 0 or more, got {getattr(self, name)!r}")


def linear_lr(update: int, n_updates: int, lr: float, lr_end: float) -> float:
    """lr at update `update` (0-based) of `n_updates`, from `lr` down to `lr_end` at the last one."""
    if n_updates <= 1:
        return lr
    return lr + (lr_end - lr) * update / (n_updates - 1)


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_value: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and returns (advantages + values)."""
    t_max = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(t_max)):
        alive = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * alive - values[t]
        running = delta + gamma * lam * alive * running
        adv[t] = running
        next_value = values[t]
    return adv, adv + values


def two_stream_advantages(rewards_e, rewards_i, values_e, values_i, dones, last_e, last_i,
                          cfg: PPOConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A = beta_E A_E + beta_I A_I with separate GAE per stream; (A, returns_E, returns_I)."""
    adv_e, ret_e = gae(rewards_e, values_e, dones, last_e, cfg.gamma, cfg.gae_lambda)
    adv_i, ret_i = gae(rewards_i, values_i, dones, last_i, cfg.gamma_intrinsic, cfg.gae_lambda)
    return cfg.beta_extrinsic * adv_e + cfg.beta_intrinsic * adv_i, ret_e, ret_i


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    return x.mean() if mask is None else (x * mask).sum() / mask.sum().clamp_min(1.0)


def ppo_losses(new_logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor, new_values: torch.Tensor,
               old_values: torch.Tensor, returns: torch.Tensor, entropy: torch.Tensor, cfg: PPOConfig,
               mask: torch.Tensor | None = None) -> dict:
    """Clipped surrogate, clipped value loss, entropy; `total` is what is minimised.

    `mask` (same shape as the log-probs, 1 for real steps) leaves padding out of every mean.
    """
    ratio = (new_logp - old_logp).exp()
    pg = masked_mean(torch.max(-advantages * ratio, -advantages * ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip)), mask)
    v_clipped = old_values + (new_values - old_values).clamp(-cfg.value_clip, cfg.value_clip)
    v_err = torch.max((new_values - returns) ** 2, (v_clipped - returns) ** 2)
    v_loss = 0.5 * (v_err.mean() if mask is None else masked_mean(v_err.mean(-1), mask))
    ent = masked_mean(entropy, mask)
    total = pg + cfg.value_coef * v_loss - cfg.entropy_coef * ent
    with torch.no_grad():
        clip_frac = masked_mean(((ratio - 1.0).abs() > cfg.clip).float(), mask)
        approx_kl = masked_mean((ratio - 1.0) - (new_logp - old_logp), mask)
    return {"total": total, "policy": pg, "value": v_loss, "entropy": ent, "clip_fraction": clip_frac,
            "approx_kl": approx_kl}


def sequence_minibatches(n_steps: int, n_envs: int, seq_len: int, num_minibatches: int,
                         rng: np.random.Generator) -> list[list[tuple[int, int]]]:
    """Minibatches of whole sequences: each a list of (env, start step) of length-`seq_len` runs.

    A sequence starts from the hidden state recorded at its first step during the rollout, so the
    GRU sees exactly what it saw when acting.
    """
    seq_len = seq_len or n_steps
    if n_steps % seq_len:
        raise ValueError(f"rollout length {n_steps} is not a multiple of seq_len {seq_len}")
    seqs = [(e, s) for e in range(n_envs) for s in range(0, n_steps, seq_len)]
    if num_minibatches > len(seqs):
        num_minibatches = len(seqs)
    order = rng.permutation(len(seqs))
    return [[seqs[i] for i in part] for part in np.array_split(order, num_minibatches)]
