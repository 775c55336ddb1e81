"""`Batch`: what one learner update takes, whatever its source (live rollouts or recordings).

All step tensors are (T, N): T steps of N columns (live: one env each; replay: packed episodes).
Each column is cut into sequences of `seq_len` steps; `hidden[k, n]` is the GRU state sequence k
of column n starts from (the state the policy acted from during the rollout; zeros for replay
columns, which start at an episode's first step).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Batch:
    obs: dict[str, torch.Tensor]  # (T, N, ...)
    starts: torch.Tensor  # (T, N) 1.0 where an episode begins (the GRU state is zeroed there)
    actions: torch.Tensor  # (T, N) long
    rewards: torch.Tensor  # (T, N) extrinsic rewards
    dones: torch.Tensor  # (T, N) 1.0 where the episode ended with this action (not bootstrapped)
    seq_len: int  # T is a multiple of it
    hidden: torch.Tensor  # (T // seq_len, N, H)
    logp: torch.Tensor | None = None  # (T, N) behaviour log-probs
    values: torch.Tensor | None = None  # (T, N, heads) behaviour values
    last_values: torch.Tensor | None = None  # (N, heads) V(s_T) to bootstrap from; None: episodes end in the batch
    rewards_i: torch.Tensor | None = None  # (T, N) intrinsic rewards (RND schemes)
    mask: torch.Tensor | None = None  # (T, N) 1.0 for real steps, 0.0 for padding; None: all real
    weights: torch.Tensor | None = None  # (T, N) per-step behaviour-cloning weights

    def __post_init__(self) -> None:
        t, n = self.rewards.shape
        if t % self.seq_len or self.hidden.shape[:2] != (t // self.seq_len, n):
            raise ValueError(f"batch of {t}x{n} steps with seq_len {self.seq_len} needs hidden of shape "
                             f"({t // self.seq_len}, {n}, H), got {tuple(self.hidden.shape)}")

    @property
    def n_steps(self) -> int:
        """Real (unpadded) steps."""
        return int(self.mask.sum()) if self.mask is not None else self.rewards.numel()
