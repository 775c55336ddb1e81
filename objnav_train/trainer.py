"""The PPO learner on live environments, CleanRL-style: storage allocated once as (T, N, ...)
tensors, filled under no_grad; every hyper-parameter in `TrainConfig` / `PPOConfig`.

Resume is exact: a checkpoint holds the agent, the optimizer, the update and step counters, the
torch and numpy generators, the learner's pending observation and GRU state, and every env
worker's state (episode progress, pose, visit counts, generators), so a run killed after a
checkpoint and resumed ends with the same parameters bit for bit as the run left alone.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.distributions import Categorical

from objnav_data.env import EnvConfig, EnvFactory, env_config
from objnav_data.errors import ObjnavError
from objnav_data.env.rewards import intrinsic_reward, reward_config

from objnav_train.config import TrainConfig, config_to_dict, save_config
from objnav_train.models import ModelConfig, make_agent
from objnav_train.ppo import gae, linear_lr, masked_mean, ppo_losses, sequence_minibatches, two_stream_advantages
from objnav_train.rnd import RND, IntrinsicNormalizer, NGUAlpha


def env_config_for(cfg: TrainConfig, split: str | None = None, order: str = "random") -> EnvConfig:
    return env_config(sim=cfg.sim, dataset_dir=cfg.dataset_dir, split=split or cfg.split,
                      procedural_scenes=cfg.procedural_scenes, episodes_per_scene=cfg.episodes_per_scene,
                      difficulties=cfg.difficulties, order=order, seed=cfg.seed, width=cfg.width, height=cfg.height,
                      depth=cfg.model == "rgbd-resnet18", n_actions=cfg.n_actions, max_steps=cfg.max_steps,
                      reward=cfg.reward)


def model_config_for(cfg: TrainConfig) -> ModelConfig:
    from objnav_data.env.rewards import reward_config

    heads = 2 if reward_config(cfg.reward).intrinsic else 1
    return ModelConfig(name=cfg.model, n_actions=cfg.n_actions, value_heads=heads, encoder_weights=cfg.encoder_weights,
                       initial_stop_prob=cfg.initial_stop_prob, freeze_encoder=cfg.freeze_encoder)


def checkpoint_path(target: str | Path) -> Path:
    """A .pt file as given, or a run directory's best checkpoint (else its latest)."""
    p = Path(target)
    if p.is_dir():
        ckpts = p / "checkpoints"
        p = ckpts / "best.pt" if (ckpts / "best.pt").exists() else ckpts / "latest.pt"
    return p


def progress_bar(frac: float, width: int = 30) -> str:
    return "#" * int(width * frac) + "-" * (width - int(width * frac))


def obs_to_torch(obs: dict) -> dict:
    return {k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()}


def env_info(infos: dict, i: int) -> dict:
    """Environment i's info dict out of a vector env's batched infos."""
    out = {}
    for k, v in infos.items():
        if k.startswith("_"):
            continue
        mask = infos.get(f"_{k}")
        if mask is not None and not mask[i]:
            continue
        out[k] = env_info(v, i) if isinstance(v, dict) else (v[i].item() if isinstance(v, np.ndarray)
                                                            and v.dtype != object else v[i])
    return out


class Storage:
    """Rollout storage, (T, N, ...) tensors allocated once."""

    def __init__(self, t: int, n: int, obs_space: gym.spaces.Dict, hidden: int, heads: int) -> None:
        self.obs = {k: torch.zeros((t, n) + s.shape, dtype=torch.as_tensor(np.zeros((), s.dtype)).dtype)
                    for k, s in obs_space.spaces.items()}
        self.starts = torch.zeros(t, n)
        self.hidden = torch.zeros(t, n, hidden)  # the GRU state before step t (after any reset)
        self.actions = torch.zeros(t, n, dtype=torch.long)
        self.logp = torch.zeros(t, n)
        self.rewards = torch.zeros(t, n)
        self.rewards_i = torch.zeros(t, n)  # intrinsic (RND schemes)
        self.dones = torch.zeros(t, n)
        self.values = torch.zeros(t, n, heads)


class Trainer:
    def __init__(self, cfg: TrainConfig, log=print) -> None:
        self.replay_data = None
        if cfg.source == "replay":  # the env fields (frame size, scenes...) come from the recordings
            from objnav_train.replay import replay_files
            from objnav_train.replay_train import replay_config

            self.replay_data = replay_files(cfg.replay)
            cfg = replay_config(cfg, self.replay_data)
        self.cfg, self.log = cfg, log
        self.run = Path(cfg.out)
        torch.set_num_threads(cfg.threads)
        torch.use_deterministic_algorithms(True)
        torch.manual_seed(cfg.seed)
        self.np_rng = np.random.default_rng(cfg.seed)
        self.mcfg = model_config_for(cfg)
        self.agent = make_agent(self.mcfg)
        params = [p for p in self.agent.parameters() if p.requires_grad]
        self.actor_params = [p for n, p in self.agent.named_parameters() if p.requires_grad and not n.startswith("value.")]
        self.reward_cfg = reward_config(cfg.reward)
        self.rnd = self.normalizer = self.ngu = None
        if self.reward_cfg.intrinsic:
            self.rnd = RND(32 if cfg.model == "cnn" else 512)
            params += [p for p in self.rnd.predictor.parameters()]
            if self.reward_cfg.scheme == "ngu-till-seen":
                self.ngu = NGUAlpha()
            else:
                self.normalizer = IntrinsicNormalizer(cfg.workers, cfg.ppo.gamma_intrinsic)
        self.optimizer = torch.optim.Adam(params, lr=cfg.ppo.lr, eps=1e-5)
        self.update = 0
        self.env_steps = 0
        self.rows: list[dict] = []
        self.val_rows: list[dict] = []
        self.best_val = -1.0
        self.recorder = None

    # ----- environments -----
    def make_envs(self) -> gym.vector.AsyncVectorEnv:
        ecfg = env_config_for(self.cfg)
        return gym.vector.AsyncVectorEnv([EnvFactory(ecfg, worker=k) for k in range(self.cfg.workers)],
                                         autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)

    # ----- checkpoints -----
    def save_checkpoint(self, envs, next_obs, next_start, hidden, name: str = "latest.pt",
                        extra: dict | None = None) -> Path:
        path = self.run / "checkpoints" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {
            "config": config_to_dict(self.cfg), "model": self.mcfg.__dict__, "agent": self.agent.state_dict(),
            "optimizer": self.optimizer.state_dict(), "update": self.update, "env_steps": self.env_steps,
            "torch_rng": torch.get_rng_state(), "np_rng": self.np_rng.bit_generator.state,
            "next_obs": next_obs, "next_start": next_start, "hidden": hidden,
            "env_states": list(envs.get_attr("state")) if envs is not None else None,
            "best_val": self.best_val, "n_rows": len(self.rows),
            "rnd": self.rnd.state_dict() if self.rnd is not None else None,
            "intrinsic_normalizer": self.normalizer.state_dict() if self.normalizer is not None else None,
            "ngu_alpha": self.ngu.state_dict() if self.ngu is not None else None,
            **(extra or {}),
        }
        tmp = path.with_name(f".{path.name}.tmp")
        torch.save(state, tmp)
        os.replace(tmp, path)
        return path

    def load_checkpoint(self, path: Path):
        state = torch.load(path, map_location="cpu", weights_only=False)
        self.agent.load_state_dict(state["agent"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.update, self.env_steps = state["update"], state["env_steps"]
        torch.set_rng_state(state["torch_rng"])
        self.np_rng.bit_generator.state = state["np_rng"]
        self.best_val = state["best_val"]
        if self.rnd is not None:
            self.rnd.load_state_dict(state["rnd"])
        if self.normalizer is not None:
            self.normalizer.load_state_dict(state["intrinsic_normalizer"])
        if self.ngu is not None:
            self.ngu.load_state_dict(state["ngu_alpha"])
        metrics = self.run / "metrics.parquet"
        if metrics.exists():
            self.rows = pq.read_table(metrics).to_pylist()[: state["n_rows"]]
        val = self.run / "val.parquet"
        if val.exists():
            self.val_rows = [r for r in pq.read_table(val).to_pylist() if r["update"] <= self.update]
        return state

    # ----- the loop -----
    def init_from(self, path: str, encoder_only: bool = False) -> None:
        """Start from another run's agent weights (a checkpoint file or run directory), or only its encoder's."""
        flag = "--init-encoder" if encoder_only else "--init"
        p = checkpoint_path(path)
        if not p.is_file():
            raise ObjnavError(f"{flag} {path}: no checkpoint there (a .pt file or a run directory)")
        state, target = torch.load(p, map_location="cpu", weights_only=False)["agent"], self.agent
        if encoder_only:
            state = {k.removeprefix("encoder."): v for k, v in state.items() if k.startswith("encoder.")}
            target = self.agent.encoder
        try:
            target.load_state_dict(state)
        except RuntimeError as exc:
            raise ObjnavError(f"{flag} {path}: its {'encoder' if encoder_only else 'agent'} does not fit this "
                              f"run's model {self.cfg.model!r} ({str(exc).splitlines()[0]})") from None

    def init_weights(self) -> None:
        """The starting weights a fresh run takes from other runs (`init`, then `init_encoder`)."""
        if self.cfg.init:
            self.init_from(self.cfg.init)
        if self.cfg.init_encoder:
            self.init_from(self.cfg.init_encoder, encoder_only=True)

    def resume_state(self) -> dict:
        """Load checkpoints/latest.pt into the learner; the checkpoint's dict for the rest."""
        latest = self.run / "checkpoints" / "latest.pt"
        if not latest.exists():
            raise ObjnavError(f"--resume {self.run}: no checkpoints/latest.pt to resume from")
        state = self.load_checkpoint(latest)
        self.log(f"resumed {self.run} at update {self.update} ({self.env_steps} "
                 f"{'recorded' if self.cfg.source == 'replay' else 'env'} steps)")
        return state

    def train(self, resume: bool = False) -> dict:
        cfg, agent = self.cfg, self.agent
        if cfg.source == "replay":
            return self._train_replay(resume)
        self.run.mkdir(parents=True, exist_ok=True)
        save_config(cfg, self.run / "config.yaml")
        if not resume:
            self.init_weights()
        envs = self.make_envs()
        try:
            if resume:
                state = self.resume_state()
                envs.reset(seed=[cfg.seed + k for k in range(cfg.workers)])
                envs.set_attr("state", state["env_states"])
                next_obs, next_start, hidden = state["next_obs"], state["next_start"], state["hidden"]
            else:
                obs, infos = envs.reset(seed=[cfg.seed + k for k in range(cfg.workers)])
                next_obs = obs_to_torch(obs)
                next_start = torch.ones(cfg.workers)
                hidden = agent.initial_hidden(cfg.workers)
                if cfg.record:
                    self.recorder = TrainingRecorder(cfg.record, cfg)
                    self.recorder.start(obs, infos)
            return self._loop(envs, next_obs, next_start, hidden)
        finally:
            envs.close()
            if self.recorder is not None:
                self.recorder.close()

    def _train_replay(self, resume: bool) -> dict:
        from objnav_train.replay_train import train_from_replay

        data = self.replay_data
        self.run.mkdir(parents=True, exist_ok=True)
        save_config(self.cfg, self.run / "config.yaml")
        self.log(f"replay: {len(data.files)} complete episodes, {data.steps} steps, policies {', '.join(data.policies)}"
                 + (f" ({data.skipped} truncated episodes left out)" if data.skipped else ""))
        state = self.resume_state() if resume else None
        if not resume:
            self.init_weights()
        return train_from_replay(self, data, state)

    def _loop(self, envs, next_obs, next_start, hidden) -> dict:
        cfg, agent = self.cfg, self.agent
        T, N = cfg.rollout, cfg.workers
        st = Storage(T, N, envs.single_observation_space, self.mcfg.hidden, self.mcfg.value_heads)
        t_start = time.perf_counter()
        steps_at_start = self.env_steps
        ended: list[dict] = []
        while self.update < cfg.n_updates:
            lr = linear_lr(self.update, cfg.n_updates, cfg.ppo.lr, cfg.ppo.lr_end)
            for g in self.optimizer.param_groups:
                g["lr"] = lr
            t0 = time.perf_counter()
            finished = []
            with torch.no_grad():
                for t in range(T):
                    for k, v in next_obs.items():
                        st.obs[k][t] = v
                    st.starts[t] = next_start
                    hidden = hidden * (1.0 - next_start).view(1, N, 1)
                    st.hidden[t] = hidden[0]
                    logits, values, hidden = agent({k: v[None] for k, v in next_obs.items()}, hidden,
                                                   torch.zeros(1, N))
                    dist = Categorical(logits=logits[0])
                    action = dist.sample()
                    st.actions[t], st.logp[t], st.values[t] = action, dist.log_prob(action), values[0]
                    obs, reward, term, trunc, infos = envs.step(action.numpy())
                    done = np.logical_or(term, trunc)
                    st.rewards[t] = torch.as_tensor(reward, dtype=torch.float32)
                    st.dones[t] = torch.as_tensor(done, dtype=torch.float32)
                    extra = None
                    if self.rnd is not None:
                        extra = self._intrinsic(obs, done, infos)
                        st.rewards_i[t] = torch.as_tensor(extra["intrinsic_reward"], dtype=torch.float32)
                    if self.recorder is not None:
                        self.recorder.step(action.numpy(), obs, reward, term, trunc, infos,
                                           dist.probs.numpy(), values[0].numpy(), st.logp[t].numpy(), extra)
                    for i in np.flatnonzero(done):
                        finished.append(env_info(infos["final_info"], int(i)))
                    next_obs = obs_to_torch(obs)
                    next_start = torch.as_tensor(done, dtype=torch.float32)
                self.env_steps += T * N
                _, last_values, _ = agent({k: v[None] for k, v in next_obs.items()},
                                          hidden * (1.0 - next_start).view(1, N, 1), torch.zeros(1, N))
            rollout_s = time.perf_counter() - t0
            if self.rnd is not None:  # two streams: A = beta_E A_E + beta_I A_I, a value head each
                adv, ret_e, ret_i = two_stream_advantages(st.rewards, st.rewards_i, st.values[..., 0],
                                                          st.values[..., 1], st.dones, last_values[0, :, 0],
                                                          last_values[0, :, 1], cfg.ppo)
                returns = torch.stack([ret_e, ret_i], -1)
            else:
                adv, returns = gae(st.rewards, st.values[..., 0], st.dones, last_values[0, :, 0], cfg.ppo.gamma,
                                   cfg.ppo.gae_lambda)
                returns = returns[..., None]
            t1 = time.perf_counter()
            losses = self._ppo_update(st, adv, returns)
            learn_s = time.perf_counter() - t1
            self.update += 1
            ended += finished
            row = {"update": self.update, "env_steps": self.env_steps, "lr": lr,
                   "episodes": len(finished),
                   "success": float(np.mean([f["success"] for f in finished])) if finished else float("nan"),
                   "spl": float(np.mean([f["spl"] for f in finished])) if finished else float("nan"),
                   "episode_length": float(np.mean([f["episode_length"] for f in finished])) if finished else float("nan"),
                   "return": float(np.mean([f["return"] for f in finished])) if finished else float("nan"),
                   "env_steps_per_s": T * N / rollout_s, "learner_samples_per_s": T * N * cfg.ppo.epochs / learn_s,
                   "intrinsic_reward": float(st.rewards_i.mean()), **losses}
            self.rows.append(row)
            self._progress(row, t_start, steps_at_start, ended)
            self._write_metrics()
            last = self.update == cfg.n_updates
            if (cfg.val_every and self.update % cfg.val_every == 0) or last:
                self._validate()
            if self.update % cfg.checkpoint_every == 0 or last:
                self.save_checkpoint(envs, next_obs, next_start, hidden)
        return {"updates": self.update, "env_steps": self.env_steps, "rows": self.rows}

    def _ppo_update(self, st, adv: torch.Tensor, returns: torch.Tensor, mask: torch.Tensor | None = None,
                    seq: int | None = None) -> dict:
        """PPO epochs over (T, N) storage (live) or a packed replay batch (`mask`, whole columns)."""
        cfg, agent = self.cfg.ppo, self.agent
        T, N = st.rewards.shape
        seq = seq or cfg.seq_len or T
        sums: dict[str, float] = {}
        count = 0
        warmup = self.update < cfg.critic_warmup  # the critic catches up with a pretrained actor first
        for p in self.actor_params:
            p.requires_grad_(not warmup)
        for _ in range(cfg.epochs):
            for batch in sequence_minibatches(T, N, seq, cfg.num_minibatches, self.np_rng):
                envs = torch.tensor([e for e, _ in batch])
                starts = torch.tensor([s for _, s in batch])
                steps = starts.view(1, -1) + torch.arange(seq).view(-1, 1)  # (seq, B)
                cols = envs.view(1, -1).expand(seq, -1)
                obs = {k: v[steps, cols] for k, v in st.obs.items()}
                h0 = st.hidden[starts, envs].unsqueeze(0)
                logits, values, _ = agent(obs, h0, st.starts[steps, cols] * (steps > starts.view(1, -1)).float())
                dist = Categorical(logits=logits)
                a = adv[steps, cols]
                m = mask[steps, cols] if mask is not None else None
                if cfg.normalize_advantages:
                    if m is None:
                        a = (a - a.mean()) / (a.std() + 1e-8)
                    else:
                        mu = masked_mean(a, m)
                        a = (a - mu) / (masked_mean((a - mu) ** 2, m).sqrt() + 1e-8)
                out = ppo_losses(dist.log_prob(st.actions[steps, cols]), st.logp[steps, cols], a,
                                 values, st.values[steps, cols], returns[steps, cols], dist.entropy(), cfg, m)
                loss = cfg.value_coef * out["value"] if warmup else out["total"]
                if self.rnd is not None:  # the predictor learns the target on this minibatch's frames
                    rgb = obs["rgb"].reshape(-1, *obs["rgb"].shape[2:])
                    out["rnd"] = self.rnd.error(agent.features(rgb)).mean()
                    loss = loss + out["rnd"]
                self.optimizer.zero_grad()
                loss.backward()
                params = list(agent.parameters()) + (list(self.rnd.predictor.parameters()) if self.rnd else [])
                grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()
                for k, v in out.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach())
                sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(grad_norm)
                count += 1
        return {f"loss_{k}" if k in ("total", "policy", "value", "rnd") else k: v / count for k, v in sums.items()}

    def _intrinsic(self, obs: dict, done: np.ndarray, infos: dict) -> dict:
        """Intrinsic rewards of this step from RND errors on the new observations (the final one
        where an episode ended), through the env's hook `rewards.intrinsic_reward`."""
        rgb = np.array(obs["rgb"])
        for i in np.flatnonzero(done):
            rgb[i] = infos["final_obs"][i]["rgb"]
        with torch.no_grad():
            err = self.rnd.error(self.agent.features(torch.as_tensor(rgb))).numpy().astype(np.float64)
        alpha = self.ngu(err) if self.ngu is not None else np.ones_like(err)
        r = np.zeros_like(err)
        for i in range(len(err)):
            info = env_info(infos["final_info"], i) if done[i] else env_info(infos, i)
            r[i] = intrinsic_reward(self.reward_cfg, info["intrinsic_inputs"], err[i], alpha[i])
        if self.normalizer is not None:
            r = self.normalizer(r, done)
        return {"rnd_error": err, "ngu_alpha": alpha, "intrinsic_reward": r}

    # ----- reporting -----
    def _progress(self, row: dict, t_start: float, steps0: int, ended: list) -> None:
        recent = ended[-100:]
        succ = np.mean([e["success"] for e in recent]) if recent else float("nan")
        spl = np.mean([e["spl"] for e in recent]) if recent else float("nan")
        rate = (self.env_steps - steps0) / max(time.perf_counter() - t_start, 1e-9)
        bar = progress_bar(self.update / self.cfg.n_updates)
        self.log(f"[{bar}] update {self.update}/{self.cfg.n_updates}  {self.env_steps} steps  {rate:,.0f} steps/s  "
                 f"success {succ:.2f}  SPL {spl:.2f} (last {len(recent)} episodes)  loss {row['loss_total']:.3f}")

    def _write_metrics(self) -> None:
        tmp = self.run / ".metrics.parquet.tmp"
        pq.write_table(pa.Table.from_pylist(self.rows), tmp)
        os.replace(tmp, self.run / "metrics.parquet")

    def _validate(self) -> None:
        from objnav_train.evaluate import evaluate_agent

        r = evaluate_agent(self.agent, env_config_for(self.cfg, split=self.cfg.val_split, order="sequential"),
                           episodes=self.cfg.val_episodes, seed=self.cfg.seed + 12345)
        row = {"update": self.update, "env_steps": self.env_steps, "success": r["success"], "spl": r["spl"],
               "episodes": r["episodes"]}
        self.val_rows.append(row)
        tmp = self.run / ".val.parquet.tmp"
        pq.write_table(pa.Table.from_pylist(self.val_rows), tmp)
        os.replace(tmp, self.run / "val.parquet")
        self.log(f"validation at update {self.update}: success {r['success']:.3f}, SPL {r['spl']:.3f} "
                 f"over {r['episodes']} {self.cfg.val_split} episodes")
        if r["success"] > self.best_val:
            self.best_val = r["success"]
            self.save_checkpoint(None, None, None, None, name="best.pt")


class TrainingRecorder:
    """Writes every rollout step of every worker to a recording, with the policy's outputs."""

    def __init__(self, directory: str, cfg: TrainConfig) -> None:
        from objnav_data.recording.writer import RecordingWriter

        self.writer = RecordingWriter(directory, meta={"command": sys.argv, "train_config": config_to_dict(cfg)})
        self.episodes: list = []
        self.seq = 0

    def _begin(self, obs: dict, info: dict) -> object:
        ep = self.writer.begin(obs, info, policy="ppo", seq=self.seq)
        self.seq += 1
        return ep

    def start(self, obs: dict, infos: dict) -> None:
        n = len(obs["goal"])
        self.episodes = [self._begin({k: v[i] for k, v in obs.items()}, env_info(infos, i)) for i in range(n)]

    def step(self, actions, obs, rewards, term, trunc, infos, probs, values, logp, extra=None) -> None:
        for i, ep in enumerate(self.episodes):
            out = {"log_prob": float(logp[i]), "action_probs": probs[i], "values": values[i]}
            if extra is not None:
                out.update({k: float(v[i]) for k, v in extra.items()})
            done = bool(term[i] or trunc[i])
            if done:
                final_obs = infos["final_obs"][i]
                ep.step(int(actions[i]), final_obs, float(rewards[i]), env_info(infos["final_info"], i),
                        bool(term[i]), bool(trunc[i]), out)
                self.writer.finished(ep)
                self.episodes[i] = self._begin({k: v[i] for k, v in obs.items()}, env_info(infos, i))
            else:
                ep.step(int(actions[i]), {k: v[i] for k, v in obs.items()}, float(rewards[i]), env_info(infos, i),
                        False, False, out)

    def close(self) -> None:
        for ep in self.episodes:
            ep.abort()  # episodes in flight stay as readable .part files
        self.writer.close()
