"""The learner on recorded rollouts (`objnav-train --source replay DIR...`).

Two objectives:
- `ppo`: PPO's clipped update on recordings made by a policy that logged its log-probs and
  values (`objnav-train --record`, `objnav-train eval --record`). The ratio is
  pi_theta(a|h) / mu(a|h) with mu the *recorded* behaviour policy, advantages come from GAE over
  the recorded rewards and the behaviour critic's recorded values, and value clipping is around
  those values. This is off-policy data: the further the learner moves from the recording policy,
  the more of the batch the clip cuts off (watch `clip_fraction`); it is PPO's update on stale
  data, not an off-policy correction like V-trace.
- `bc`: behaviour cloning of the recorded actions (cross-entropy), optionally with inflection
  weighting (N / n_I on steps whose action differs from the previous one).

Every `--steps` counts recorded steps consumed; each update takes whole episodes until at least
`replay_batch` steps, and the episodes are reshuffled every pass over the data.
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import torch

from objnav_data.errors import ObjnavError
from objnav_data.env.rewards import reward_config

from objnav_train.config import TrainConfig
from objnav_train.ppo import gae, linear_lr
from objnav_train.replay import ReplayFiles, ReplayStream, bc_loss, features_dir, inflection_coefficient, load_sequence, pack
from objnav_train.trainer import progress_bar

ENV_FIELDS = ("sim", "procedural_scenes", "episodes_per_scene", "width", "height", "n_actions", "max_steps")


def replay_config(cfg: TrainConfig, data: ReplayFiles) -> TrainConfig:
    """The run's env fields (for validation and eval) from what the recordings were made with."""
    env = data.env_config
    if not env:
        return cfg
    values = {k: env[k] for k in ENV_FIELDS if k in env}
    reward = env.get("reward") or {}
    if reward.get("scheme"):
        values["reward"] = reward["scheme"]
    values["difficulties"] = tuple(env.get("difficulties") or ())
    if cfg.dataset_dir is None and env.get("dataset_dir"):
        if not Path(env["dataset_dir"]).exists():
            raise ObjnavError(f"the recordings were made on {env['dataset_dir']}, which is not here; pass "
                              "--dataset-dir DIR for validation")
        values["dataset_dir"] = env["dataset_dir"]
    return replace(cfg, **values)


def check_features(trainer, directories: tuple[str, ...]) -> None:
    """Stored features must come from this run's frozen encoder."""
    from objnav_train.features import encoder_digest, read_features_meta

    cfg = trainer.cfg
    if cfg.model == "cnn":
        raise ObjnavError("--features: the cnn encoder is trained, so its features cannot be stored; "
                          "use rgb-resnet18 or rgbd-resnet18")
    digest = encoder_digest(trainer.agent)
    for d in directories:
        meta = read_features_meta(features_dir(Path(d), cfg.model))
        if meta["encoder_sha256"] != digest:
            raise ObjnavError(f"{d}: features were computed with encoder weights {meta['encoder_weights']!r} "
                              f"(sha256 {meta['encoder_sha256'][:12]}), not this run's ({cfg.encoder_weights!r}, "
                              f"{digest[:12]}); recompute with objnav-data features {d} --model {cfg.model} "
                              f"--encoder-weights {cfg.encoder_weights}")


def train_from_replay(trainer, data: ReplayFiles, resume_state: dict | None = None) -> dict:
    """The replay loop: updates on whole recorded episodes, metrics, validation, checkpoints."""
    cfg = trainer.cfg
    if cfg.objective == "ppo":
        if reward_config(cfg.reward).intrinsic:
            raise ObjnavError(f"--objective ppo on {cfg.reward} recordings: prediction-error bonuses come from the "
                              "live predictor and cannot be replayed; use --objective bc or a count-based scheme")
    if cfg.features:
        check_features(trainer, cfg.replay)
    load = partial(load_sequence, use_features=cfg.model if cfg.features else None,
                   depth=cfg.model == "rgbd-resnet18")
    coefficient = None
    if cfg.objective == "bc" and cfg.inflection_weighting:
        coefficient, n, n_i = inflection_coefficient(data.files, trainer.log)
        trainer.log(f"inflection weighting: {n_i} of {n} steps are inflections, weight N/n_I = {coefficient:.3f}")
    start = tuple(resume_state["replay_position"]) if resume_state else (0, 0)
    stream = ReplayStream(data.files, load, seed=cfg.seed, start=start, prefetch=cfg.replay_prefetch)
    t_start = time.perf_counter()
    samples0 = trainer.env_steps
    try:
        while trainer.update < cfg.n_updates:
            lr = linear_lr(trainer.update, cfg.n_updates, cfg.ppo.lr, cfg.ppo.lr_end)
            for g in trainer.optimizer.param_groups:
                g["lr"] = lr
            wait0 = stream.wait_s
            t0 = time.perf_counter()
            seqs = stream.take(cfg.replay_batch)
            batch = pack(seqs, trainer.mcfg.hidden, min_len=cfg.ppo.seq_len or 64, inflection=coefficient)
            t1 = time.perf_counter()
            if cfg.objective == "ppo":
                losses = _ppo_step(trainer, batch, seqs)
                passes_over_batch = cfg.ppo.epochs
            else:
                losses = _bc_step(trainer, batch)
                passes_over_batch = 1
            learn_s = time.perf_counter() - t1
            trainer.update += 1
            trainer.env_steps += batch.n_steps
            total_s = time.perf_counter() - t0
            row = {"update": trainer.update, "env_steps": trainer.env_steps, "lr": lr, "episodes": len(seqs),
                   "replay_pass": stream.position[0], "behaviour_success": batch.success,
                   "learner_samples_per_s": batch.n_steps * passes_over_batch / learn_s,
                   "replay_samples_per_s": batch.n_steps / total_s,
                   "replay_wait_fraction": (stream.wait_s - wait0) / total_s,
                   "padding_fraction": 1.0 - batch.n_steps / batch.mask.numel(), **losses}
            trainer.rows.append(row)
            _progress(trainer, row, t_start, samples0)
            trainer._write_metrics()
            last = trainer.update == cfg.n_updates
            if (cfg.val_every and trainer.update % cfg.val_every == 0) or last:
                trainer._validate()
            if trainer.update % cfg.checkpoint_every == 0 or last:
                trainer.save_checkpoint(None, None, None, None, extra={"replay_position": list(stream.position)})
    finally:
        stream.close()
    return {"updates": trainer.update, "env_steps": trainer.env_steps, "rows": trainer.rows}


def _ppo_step(trainer, batch, seqs) -> dict:
    if batch.logp is None or batch.values is None:
        missing = next(s.record_id for s in seqs if s.log_probs is None or s.values is None)
        raise ObjnavError(f"episode {missing} has no recorded log-probs and values (policy outputs); PPO from replay "
                          "needs recordings made by objnav-train --record or objnav-train eval --record, "
                          "or use --objective bc")
    ppo = trainer.cfg.ppo
    adv, returns = gae(batch.rewards, batch.values[..., 0], batch.dones, torch.zeros(batch.rewards.shape[1]),
                       ppo.gamma, ppo.gae_lambda)
    # a PackedBatch carries the live Storage's names (obs, starts, hidden, actions, logp, values, rewards)
    return trainer._ppo_update(batch, adv, returns[..., None], mask=batch.mask, seq=batch.rewards.shape[0])


def _bc_step(trainer, batch) -> dict:
    cfg, agent = trainer.cfg, trainer.agent
    n_cols = batch.rewards.shape[1]
    parts = np.array_split(trainer.np_rng.permutation(n_cols), min(cfg.ppo.num_minibatches, n_cols))
    sums: dict[str, float] = {}
    for cols in parts:
        cols = torch.as_tensor(cols)
        obs = {k: v[:, cols] for k, v in batch.obs.items()}
        logits, _, _ = agent(obs, batch.hidden[:, cols], batch.starts[:, cols])
        out = bc_loss(logits, batch.actions[:, cols], batch.weights[:, cols], batch.mask[:, cols])
        trainer.optimizer.zero_grad()
        out["total"].backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(agent.parameters(), cfg.ppo.max_grad_norm)
        trainer.optimizer.step()
        for k, v in out.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach())
        sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(grad_norm)
    return {f"loss_{k}" if k in ("total", "bc") else k: v / len(parts) for k, v in sums.items()}


def _progress(trainer, row: dict, t_start: float, samples0: int) -> None:
    rate = (trainer.env_steps - samples0) / max(time.perf_counter() - t_start, 1e-9)
    bar = progress_bar(trainer.update / trainer.cfg.n_updates)
    extra = (f"accuracy {row['accuracy']:.3f}" if "accuracy" in row else
             f"clip {row['clip_fraction']:.3f}  kl {row['approx_kl']:.4f}")
    trainer.log(f"[{bar}] update {trainer.update}/{trainer.cfg.n_updates}  {trainer.env_steps} recorded steps  "
                f"{rate:,.0f} samples/s  pass {row['replay_pass']}  loss {row['loss_total']:.3f}  {extra}  "
                f"waiting for data {100 * row['replay_wait_fraction']:.0f}%")
