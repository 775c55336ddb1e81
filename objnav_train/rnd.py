"""Random network distillation on the encoder features (spec sections 3 and 5), and the running
statistics the intrinsic rewards need.

Target and predictor read the encoder output (512x7x7 for the ResNet agents, 32x7x7 for `cnn`,
detached): two 3x3 convs (stride 1, padding 0) joined by LeakyReLU, then the target one linear
layer and the predictor three linear layers joined by ReLU. The target stays at its random
initialisation; the predictor learns the MSE to it, and that loss joins the PPO loss.

- RND / RNDTillSeen: r_i = d**t * err, divided by the running std of the discounted intrinsic
  return (gamma_I), as in Burda et al.; the till-seen gate comes from the env.
- NGUTillSeen: r_i = r_count * clip(1 + (err - mu) / sigma, 1, 5), mu and sigma the running mean
  and std of err over training.
All running statistics go into checkpoints (`state_dict`, `load_state_dict`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from objnav_data.env.rewards import RewardConfig, intrinsic_reward

RND_OUT = 512


class RunningMeanStd:
    """Mean and variance of everything `update`d so far (parallel Welford / Chan et al.)."""

    def __init__(self) -> None:
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).ravel()
        if x.size == 0:
            return
        m, v, n = x.mean(), x.var(), x.size
        delta = m - self.mean
        total = self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + v * n + delta ** 2 * self.count * n / total) / total
        self.count = total

    @property
    def std(self) -> float:
        return float(np.sqrt(self.var))

    def state_dict(self) -> dict:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, d: dict) -> None:
        self.mean, self.var, self.count = d["mean"], d["var"], d["count"]


class IntrinsicNormalizer:
    """Divides intrinsic rewards by the running std of their discounted return, per env stream."""

    def __init__(self, n_envs: int, gamma: float) -> None:
        self.gamma = gamma
        self.returns = np.zeros(n_envs)
        self.stats = RunningMeanStd()

    def __call__(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """Normalise one step of rewards (n_envs,); the discounted return restarts after a done."""
        self.returns = self.returns * self.gamma + rewards
        self.stats.update(self.returns)
        out = rewards / (self.stats.std + 1e-8)
        self.returns = np.where(dones, 0.0, self.returns)
        return out

    def state_dict(self) -> dict:
        return {"returns": self.returns.copy(), "stats": self.stats.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.returns = np.array(d["returns"], dtype=np.float64)
        self.stats.load_state_dict(d["stats"])


def _trunk(channels: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(channels, 64, 3), nn.LeakyReLU(), nn.Conv2d(64, 64, 3), nn.Flatten())


class RND(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        flat = 64 * 3 * 3  # 7x7 after two 3x3 convs without padding
        self.target = nn.Sequential(_trunk(channels), nn.LeakyReLU(), nn.Linear(flat, RND_OUT))
        self.predictor = nn.Sequential(_trunk(channels), nn.LeakyReLU(), nn.Linear(flat, RND_OUT), nn.ReLU(),
                                       nn.Linear(RND_OUT, RND_OUT), nn.ReLU(), nn.Linear(RND_OUT, RND_OUT))
        for p in self.target.parameters():
            p.requires_grad_(False)

    def error(self, features: torch.Tensor) -> torch.Tensor:
        """Per-sample prediction error (B,): mean squared difference to the frozen target."""
        features = features.detach()
        with torch.no_grad():
            target = self.target(features)
        return ((self.predictor(features) - target) ** 2).mean(dim=1)


class NGUAlpha:
    """alpha = 1 + (err - mu) / sigma from running statistics of the error (clipped by the reward hook)."""

    def __init__(self) -> None:
        self.stats = RunningMeanStd()

    def __call__(self, errors: np.ndarray) -> np.ndarray:
        self.stats.update(errors)
        return 1.0 + (np.asarray(errors) - self.stats.mean) / (self.stats.std + 1e-8)

    def state_dict(self) -> dict:
        return self.stats.state_dict()

    def load_state_dict(self, d: dict) -> None:
        self.stats.load_state_dict(d)


class IntrinsicRewards:
    """The RND schemes' intrinsic reward of each env's step: the prediction error of its new
    observation's features, through the env's hook `rewards.intrinsic_reward` (the till-seen gate,
    d**t, the count bonus), then NGU's alpha or the return normaliser; statistics checkpointed."""

    def __init__(self, reward: RewardConfig, rnd: RND, n_envs: int, gamma: float) -> None:
        self.reward, self.rnd = reward, rnd
        self.ngu = NGUAlpha() if reward.scheme == "ngu-till-seen" else None
        self.normalizer = IntrinsicNormalizer(n_envs, gamma) if self.ngu is None else None

    def __call__(self, features: torch.Tensor, inputs: list[dict], dones: np.ndarray) -> dict[str, np.ndarray]:
        """`features` of the new observations (N, ...), each env's `intrinsic_inputs`; per-env arrays."""
        with torch.no_grad():
            err = self.rnd.error(features).numpy().astype(np.float64)
        alpha = self.ngu(err) if self.ngu is not None else np.ones_like(err)
        r = np.array([intrinsic_reward(self.reward, inputs[i], err[i], alpha[i]) for i in range(len(err))])
        if self.normalizer is not None:
            r = self.normalizer(r, dones)
        return {"rnd_error": err, "ngu_alpha": alpha, "intrinsic_reward": r}

    def state_dict(self) -> dict:
        return {"intrinsic_normalizer": self.normalizer.state_dict() if self.normalizer is not None else None,
                "ngu_alpha": self.ngu.state_dict() if self.ngu is not None else None}

    def load_state_dict(self, d: dict) -> None:
        if self.normalizer is not None:
            self.normalizer.load_state_dict(d["intrinsic_normalizer"])
        if self.ngu is not None:
            self.ngu.load_state_dict(d["ngu_alpha"])
