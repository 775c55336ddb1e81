"""`Learner`: the agent's optimiser and its updates, on any `Batch`: PPO (clipped surrogate,
value clipping, entropy, two-stream GAE for the RND schemes, critic warm-up) and behaviour
cloning. Pure loss functions live in `ppo.py` and `bc.py`; nothing here steps an environment.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch.distributions import Categorical

from .batch import Batch
from .bc import bc_loss
from .models import ObjectNavAgent
from .ppo import PPOConfig, gae, linear_lr, masked_mean, ppo_losses, sequence_minibatches, two_stream_advantages
from .rnd import RND


def take_rows(v: torch.Tensor, rows: torch.Tensor, shape: tuple) -> torch.Tensor:
    """`v[steps, cols]` of a (T, N, ...) tensor, as `rows` = steps * N + cols of its (T * N, ...)
    view, shaped `shape + v.shape[2:]`: the same values, 17x faster for a minibatch of 64x64 frames
    (0.23 against 3.97 ms for 512; an index_select copies whole frames, where indexing with two
    index tensors copies byte by byte)."""
    return v.reshape(-1, *v.shape[2:]).index_select(0, rows).view(*shape, *v.shape[2:])


class Learner:
    def __init__(self, agent: ObjectNavAgent, ppo: PPOConfig, rnd: RND | None, np_rng: np.random.Generator) -> None:
        self.agent, self.cfg, self.rnd, self.np_rng = agent, ppo, rnd, np_rng
        params = [p for p in agent.parameters() if p.requires_grad]
        self.actor_params = [p for n, p in agent.named_parameters() if p.requires_grad and not n.startswith("value.")]
        if rnd is not None:
            params += list(rnd.predictor.parameters())
        self.optimizer = torch.optim.Adam(params, lr=ppo.lr, eps=1e-5)
        self.timings = dict.fromkeys(("advantages_s", "backward_s", "optimizer_s"), 0.0)  # summed, for the profile

    def set_lr(self, update: int, n_updates: int) -> float:
        lr = linear_lr(update, n_updates, self.cfg.lr, self.cfg.lr_end)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        return lr

    def advantages(self, b: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """(advantages (T, N), returns (T, N, heads)): GAE, or two streams A = beta_E A_E + beta_I A_I."""
        last = b.last_values if b.last_values is not None else torch.zeros(b.rewards.shape[1], b.values.shape[-1])
        if b.rewards_i is not None:
            adv, ret_e, ret_i = two_stream_advantages(b.rewards, b.rewards_i, b.values[..., 0], b.values[..., 1],
                                                      b.dones, last[:, 0], last[:, 1], self.cfg)
            return adv, torch.stack([ret_e, ret_i], -1)
        adv, returns = gae(b.rewards, b.values[..., 0], b.dones, last[:, 0], self.cfg.gamma, self.cfg.gae_lambda)
        return adv, returns[..., None]

    def _step(self, loss: torch.Tensor, params: list) -> float:
        t0 = time.perf_counter()
        self.optimizer.zero_grad()
        loss.backward()
        t1 = time.perf_counter()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, self.cfg.max_grad_norm)
        self.optimizer.step()
        self.timings["backward_s"] += t1 - t0
        self.timings["optimizer_s"] += time.perf_counter() - t1
        return float(grad_norm)

    def ppo_update(self, b: Batch, update: int) -> dict:
        """`epochs` passes of clipped PPO over the batch's sequences; the mean of each loss term."""
        cfg, agent = self.cfg, self.agent
        t0 = time.perf_counter()
        adv, returns = self.advantages(b)
        self.timings["advantages_s"] += time.perf_counter() - t0
        T, N = b.rewards.shape
        seq = b.seq_len
        warmup = update < cfg.critic_warmup  # the critic catches up with a pretrained actor first
        for p in self.actor_params:
            p.requires_grad_(not warmup)
        params = list(agent.parameters()) + (list(self.rnd.predictor.parameters()) if self.rnd else [])
        sums: dict[str, float] = {}
        count = 0
        for _ in range(cfg.epochs):
            for minibatch in sequence_minibatches(T, N, seq, cfg.num_minibatches, self.np_rng):
                envs = torch.tensor([e for e, _ in minibatch])
                starts = torch.tensor([s for _, s in minibatch])
                steps = starts.view(1, -1) + torch.arange(seq).view(-1, 1)  # (seq, B)
                cols = envs.view(1, -1).expand(seq, -1)
                rows = (steps * N + cols).reshape(-1)  # (seq * B) rows of the (T * N) steps

                def take(v: torch.Tensor) -> torch.Tensor:  # v[steps, cols] of a (T, N, ...) tensor
                    return take_rows(v, rows, steps.shape)

                obs = {k: take(v) for k, v in b.obs.items()}
                h0 = b.hidden[starts // seq, envs].unsqueeze(0)  # the state each sequence starts from
                # the encoder once for both the agent and the RND predictor (which reads it detached)
                feats = agent.features(obs["rgb"].reshape(-1, *obs["rgb"].shape[2:])) if self.rnd is not None else None
                logits, values, _ = agent(obs, h0, take(b.starts) * (steps > starts.view(1, -1)).float(), feats)
                dist = Categorical(logits=logits)
                a = take(adv)
                m = take(b.mask) if b.mask is not None else None
                if cfg.normalize_advantages:
                    if m is None:
                        a = (a - a.mean()) / (a.std() + 1e-8)
                    else:
                        mu = masked_mean(a, m)
                        a = (a - mu) / (masked_mean((a - mu) ** 2, m).sqrt() + 1e-8)
                out = ppo_losses(dist.log_prob(take(b.actions)), take(b.logp), a, values, take(b.values),
                                 take(returns), dist.entropy(), cfg, m)
                loss = cfg.value_coef * out["value"] if warmup else out["total"]
                if self.rnd is not None:  # the predictor learns the target on this minibatch's frames
                    out["rnd"] = self.rnd.error(feats).mean()
                    loss = loss + out["rnd"]
                grad_norm = self._step(loss, params)
                for k, v in out.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach())
                sums["grad_norm"] = sums.get("grad_norm", 0.0) + grad_norm
                count += 1
        return {f"loss_{k}" if k in ("total", "policy", "value", "rnd") else k: v / count for k, v in sums.items()}

    def bc_update(self, b: Batch) -> dict:
        """One pass of weighted cross-entropy of the batch's actions, columns in random minibatches."""
        agent = self.agent
        n_cols = b.rewards.shape[1]
        parts = np.array_split(self.np_rng.permutation(n_cols), min(self.cfg.num_minibatches, n_cols))
        sums: dict[str, float] = {}
        for cols in parts:
            cols = torch.as_tensor(cols)
            obs = {k: v.index_select(1, cols) for k, v in b.obs.items()}  # v[:, cols], 5x faster for frames
            logits, _, _ = agent(obs, b.hidden[:, cols], b.starts[:, cols])
            out = bc_loss(logits, b.actions[:, cols], b.weights[:, cols], b.mask[:, cols])
            grad_norm = self._step(out["total"], list(agent.parameters()))
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            sums["grad_norm"] = sums.get("grad_norm", 0.0) + grad_norm
        return {f"loss_{k}" if k in ("total", "bc") else k: v / len(parts) for k, v in sums.items()}
