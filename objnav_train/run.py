"""One run loop for every source: a sampler makes a `Batch` (live rollouts or recorded episodes),
the `Learner` updates on it, then metrics, validation and checkpoints.

Resume is exact: a checkpoint holds everything the loop depends on (`checkpoint.py`), so a run
killed after a checkpoint and resumed ends with the same parameters bit for bit as one left alone.
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from objnav_data.env.vector import make_vector_env
from objnav_data.errors import ObjnavError
from objnav_data.typed_config import to_dict

from . import checkpoint
from .config import TrainConfig, save_config, with_precision_resolved
from .evaluate import evaluate_agent
from .learner import Learner
from .live_sampler import LiveSampler
from .metrics import RunLog, episode_means
from .models import UNNAMED_PRECISION, agent_meta, make_agent, native_bf16
from .replay import replay_files
from .replay_sampler import ReplaySampler, check_replay, replay_config
from .rnd import RND, IntrinsicRewards
from .training_recorder import TrainingRecorder


def seeded_agent(cfg: TrainConfig):
    """The run's agent at its initial weights (torch seeded with the run's seed, as `train` does)."""
    torch.manual_seed(cfg.seed)
    return make_agent(cfg.model, cfg.env.n_actions, 2 if cfg.env.reward.intrinsic else 1)


def train(cfg: TrainConfig, resume: bool = False, log=print, until_update: int | None = None,
          explicit: tuple[str, ...] = ()) -> dict:
    """Train as `cfg` says (resume from `cfg.out`'s latest checkpoint); the counters and metric rows.

    `until_update` ends this call after that update, checkpointed, as a kill would, so a long run
    can be done in pieces (`--resume` continues it exactly). `explicit`: the config keys the user
    set, which replay refuses to replace with the recordings' values (`replay_config`)."""
    data = None
    if cfg.source == "replay":  # the env fields (frame size, scenes...) come from the recordings
        data = replay_files(cfg.replay.recordings)
        cfg = replay_config(cfg, data, explicit)
    cfg = with_precision_resolved(cfg)  # the run's config and checkpoints say which precision it took
    run = Path(cfg.out)
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    agent = seeded_agent(cfg)
    if cfg.model.precision == "bfloat16" and not native_bf16():
        log("model.precision bfloat16: this CPU has no native bf16 (AVX512-BF16, AMX), so torch emulates it, "
            "slower than float32 (--set model.precision=float32)")
    np_rng = np.random.default_rng(cfg.seed)
    rnd = RND(32 if cfg.model.name == "cnn" else 512) if cfg.env.reward.intrinsic else None
    learner = Learner(agent, cfg.ppo, rnd, np_rng)
    intrinsic = IntrinsicRewards(cfg.env.reward, rnd, cfg.workers, cfg.ppo.gamma_intrinsic) if rnd else None
    resumed = None  # the checkpoint a resumed run continues from
    if not resume:  # --init files are checked before anything is written
        if cfg.init:
            checkpoint.init_from(agent, cfg.init)
        if cfg.init_encoder:
            checkpoint.init_from(agent, cfg.init_encoder, encoder_only=True)
        if data is not None:  # what cannot be replayed is refused before the run directory is made
            check_replay(cfg, data, agent)
    else:  # likewise a checkpoint that cannot continue as configured, before its config.yaml is rewritten
        latest = run / "checkpoints" / "latest.pt"
        if not latest.exists():
            raise ObjnavError(f"--resume {run}: no checkpoints/latest.pt to resume from")
        resumed = checkpoint.load(latest, "--resume")
        trained = resumed["model"]["config"].get("precision", UNNAMED_PRECISION)
        if trained != cfg.model.precision:
            raise ObjnavError(f"--resume {run}: its checkpoint trained in {trained}, the config asks for "
                              f"{cfg.model.precision}; resume with model.precision {trained}")
    log("config:\n" + yaml.safe_dump(to_dict(cfg), sort_keys=False))
    run.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run / "config.yaml")
    runlog = RunLog(run, cfg.n_updates, log)
    counters = {"update": 0, "env_steps": 0, "best_val": -1.0}

    def state(sampler_state: dict | None) -> dict:
        return {"config": to_dict(cfg), "model": agent_meta(agent), "agent": agent.state_dict(),
                "optimizer": learner.optimizer.state_dict(), **counters,
                "torch_rng": torch.get_rng_state(), "np_rng": np_rng.bit_generator.state, "n_rows": len(runlog.rows),
                "rnd": rnd.state_dict() if rnd is not None else None,
                **(intrinsic.state_dict() if intrinsic is not None else {"intrinsic_normalizer": None,
                                                                         "ngu_alpha": None}),
                **(sampler_state or {})}

    def restore() -> dict:
        nonlocal resumed
        st, resumed = resumed, None  # not held for the rest of the run
        agent.load_state_dict(st["agent"])
        learner.optimizer.load_state_dict(st["optimizer"])
        counters.update(update=st["update"], env_steps=st["env_steps"], best_val=st["best_val"])
        torch.set_rng_state(st["torch_rng"])
        np_rng.bit_generator.state = st["np_rng"]
        if rnd is not None:
            rnd.load_state_dict(st["rnd"])
        if intrinsic is not None:
            intrinsic.load_state_dict(st)
        runlog.restore(st["n_rows"], st["update"])
        log(f"resumed {run} at update {st['update']} ({st['env_steps']} "
            f"{'recorded' if cfg.source == 'replay' else 'env'} steps)")
        return st

    def validate() -> None:
        r = evaluate_agent(agent, cfg.val_env(), episodes=cfg.val_episodes, seed=cfg.seed + 12345)
        runlog.add_validation({"update": counters["update"], "env_steps": counters["env_steps"],
                               "success": r["success"], "spl": r["spl"], "episodes": r["episodes"]})
        log(f"validation at update {counters['update']}: success {r['success']:.3f}, SPL {r['spl']:.3f} "
            f"over {r['episodes']} {cfg.val_split} episodes")
        if r["success"] > counters["best_val"]:
            counters["best_val"] = r["success"]
            checkpoint.save(run / "checkpoints" / "best.pt", state(None))

    if data is not None:
        log(f"replay: {len(data.files)} complete episodes, {data.steps} steps, policies {', '.join(data.policies)}"
            + (f" ({data.skipped} truncated episodes left out)" if data.skipped else ""))
        st = restore() if resume else None
        if resume:
            check_replay(cfg, data, agent)
        sampler = ReplaySampler(cfg, data, cfg.model.hidden, tuple(st["replay_position"]) if st else (0, 0), log)
    else:
        recorder = None
        if cfg.record and not resume:
            recorder = TrainingRecorder(cfg.record, {"train_config": to_dict(cfg)}, cfg.record_writer)
        if cfg.backend == "ray":
            from objnav_data.env.ray_vector import RayVectorEnv

            envs = RayVectorEnv(cfg.env, cfg.workers, cfg.ray_address, log)
        else:
            envs = make_vector_env(cfg.env, cfg.workers, cfg.vector)
        sampler = LiveSampler(envs, agent, cfg.rollout, cfg.ppo.seq_len, intrinsic, recorder, log)
        seeds = [cfg.seed + k for k in range(cfg.workers)]
        if cfg.backend == "ray":
            placed = collections.Counter(sampler.envs.node_ids())
            log(f"ray: {cfg.workers} env workers on {len(placed)} node(s): "
                + ", ".join(f"{n} on {node[:12]}" for node, n in placed.items()))
        try:
            if resume:
                sampler.load_state_dict(restore(), seeds)
            else:
                sampler.start(seeds)
        except BaseException:
            sampler.close()
            raise
    collect_s = collect_steps = 0.0
    try:
        runlog.start(counters["env_steps"])
        while counters["update"] < min(cfg.n_updates, until_update or cfg.n_updates):
            lr = learner.set_lr(counters["update"], cfg.n_updates)
            t0 = time.perf_counter()
            batch, collected = sampler.collect()
            t1 = time.perf_counter()
            spent = dict(learner.timings)
            if data is not None and cfg.replay.objective == "bc":
                losses, passes = learner.bc_update(batch), 1
            else:
                losses, passes = learner.ppo_update(batch, counters["update"]), cfg.ppo.epochs
            learn_s = time.perf_counter() - t1
            counters["update"] += 1
            counters["env_steps"] += batch.n_steps
            row = {"update": counters["update"], "env_steps": counters["env_steps"], "lr": lr}
            if data is not None:
                total_s = time.perf_counter() - t0
                waited = collected.pop("wait_s")
                row.update(collected, learner_samples_per_s=batch.n_steps * passes / learn_s,
                           replay_samples_per_s=batch.n_steps / total_s,
                           replay_wait_fraction=waited / total_s)
            else:
                collect_s, collect_steps = collect_s + t1 - t0, collect_steps + batch.n_steps
                runlog.episodes.extend(collected)
                row.update(episode_means(collected), env_steps_per_s=batch.n_steps / (t1 - t0),
                           learner_samples_per_s=batch.n_steps * passes / learn_s,
                           intrinsic_reward=float(sampler.rewards_i.mean()),
                           time_env_s=sampler.timings["env_s"], time_policy_s=sampler.timings["policy_s"],
                           time_collect_s=t1 - t0, time_learn_s=learn_s,
                           **{f"time_{k}": learner.timings[k] - spent[k] for k in spent})
            row.update(losses)
            runlog.add(row)
            runlog.progress(row, replay=data is not None)
            last = counters["update"] == cfg.n_updates
            if (cfg.val_every and counters["update"] % cfg.val_every == 0) or last:
                validate()
            if counters["update"] % cfg.checkpoint_every == 0 or last or counters["update"] == until_update:
                runlog.flush()
                checkpoint.save(run / "checkpoints" / "latest.pt", state(sampler.state_dict()))
        if cfg.backend == "ray" and collect_s > 0:  # per node: its envs' share of the collected steps
            placed = collections.Counter(sampler.envs.node_ids())
            log("ray: env steps/s per node while collecting: " + ", ".join(
                f"{node[:12]} {collect_steps * n / cfg.workers / collect_s:,.0f} ({n} worker(s))"
                for node, n in placed.items()))
    finally:
        sampler.close()
        if runlog.rows:
            runlog.flush()
    return {"updates": counters["update"], "env_steps": counters["env_steps"], "rows": runlog.rows, "config": cfg}
