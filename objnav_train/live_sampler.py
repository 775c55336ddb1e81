"""`LiveSampler`: rollouts of the current policy on live environments (a gymnasium vector env:
all envs in this process, or one process each), into storage allocated once as (T, N, ...)
tensors, handed to the learner as a `Batch`. The policy runs once per step for all envs, under
`torch.inference_mode`. Episode metrics of the rollout come with it; the recorder, when set,
writes every step with the policy's outputs."""

from __future__ import annotations

import copy
import time

import gymnasium as gym
import numpy as np
import torch
from torch.distributions import Categorical

from objnav_data.errors import ObjnavError


from .batch import Batch
from .models import ObjectNavAgent
from .rnd import IntrinsicRewards
from .training_recorder import TrainingRecorder
from .vector_info import env_infos


MAX_RECOLLECTS = 20  # attempts at one rollout on a vector env that loses workers


def obs_to_torch(obs: dict) -> dict:
    return {k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()}


class LiveSampler:
    def __init__(self, envs: gym.vector.VectorEnv, agent: ObjectNavAgent, rollout: int, seq_len: int,
                 intrinsic: IntrinsicRewards | None = None, recorder: TrainingRecorder | None = None,
                 log=None) -> None:
        self.envs, self.agent, self.intrinsic, self.recorder = envs, agent, intrinsic, recorder
        self.log = log or (lambda line: None)
        n = envs.num_envs
        self.T, self.N = rollout, n
        self.seq_len = seq_len if 0 < seq_len < rollout else rollout  # 0 or longer: whole rollouts
        heads = agent.value_heads
        space = envs.single_observation_space
        self.obs = {k: torch.zeros((rollout, n) + s.shape, dtype=torch.as_tensor(np.zeros((), s.dtype)).dtype)
                    for k, s in space.spaces.items()}
        self.starts = torch.zeros(rollout, n)
        self.hidden_at = torch.zeros(rollout // self.seq_len, n, agent.cfg.hidden)  # at each sequence's start
        self.actions = torch.zeros(rollout, n, dtype=torch.long)
        self.logp = torch.zeros(rollout, n)
        self.rewards = torch.zeros(rollout, n)
        self.rewards_i = torch.zeros(rollout, n)
        self.dones = torch.zeros(rollout, n)
        self.values = torch.zeros(rollout, n, heads)
        self.next_obs = self.next_start = self.hidden = None

    def start(self, seeds: list[int], record: bool = False) -> None:
        """Reset every env (fresh run): the first observations, every column at an episode start."""
        self.seeds = seeds
        obs, infos = self.envs.reset(seed=seeds)
        self.next_obs = obs_to_torch(obs)
        self.next_start = torch.ones(self.N)
        self.hidden = self.agent.initial_hidden(self.N)
        if self.recorder is not None:
            self.recorder.start(obs, infos)

    # ----- exact resume -----
    def state_dict(self) -> dict:
        return {"next_obs": self.next_obs, "next_start": self.next_start, "hidden": self.hidden,
                "env_states": list(self.envs.get_attr("state"))}

    def load_state_dict(self, state: dict, seeds: list[int]) -> None:
        self.seeds = seeds
        self.envs.reset(seed=seeds)
        self.envs.set_attr("state", state["env_states"])
        self.next_obs, self.next_start, self.hidden = state["next_obs"], state["next_start"], state["hidden"]

    # ----- one rollout -----
    def collect(self) -> tuple[Batch, list[dict]]:
        """T steps of every env under the current policy; (the batch, infos of finished episodes).
        On a vector env that can lose workers (Ray), a rollout cut by a lost worker is collected
        again from where it started: the envs' states, the sampling generator and the intrinsic
        reward's statistics are put back first, so the run goes on as if nothing had happened."""
        if not getattr(self.envs, "recoverable", False):
            return self._collect()
        from objnav_data.env.ray_vector import EnvWorkersLost

        saved = (copy.deepcopy(self.state_dict()), torch.get_rng_state(),  # next_obs may alias the env buffer
                 copy.deepcopy(self.intrinsic.state_dict()) if self.intrinsic is not None else None)
        for attempt in range(1, MAX_RECOLLECTS + 1):
            try:
                if attempt > 1:  # back to where the rollout started (replacements may be lost too)
                    state, rng, intrinsic = saved
                    self.load_state_dict(copy.deepcopy(state), self.seeds)
                    torch.set_rng_state(rng)
                    if intrinsic is not None:
                        self.intrinsic.load_state_dict(copy.deepcopy(intrinsic))
                return self._collect()
            except EnvWorkersLost as exc:
                if self.recorder is not None:  # its files hold the cut rollout's steps already
                    raise ObjnavError(f"{exc} while recording the rollouts: the run stops here; "
                                      "continue it with --resume (from its last checkpoint)") from None
                self.log(f"{exc}: collecting this rollout again from its start")
        raise ObjnavError(f"env workers lost {MAX_RECOLLECTS} times in one rollout: the cluster cannot keep "
                          "them; the run stops here (continue it with --resume)")

    def _collect(self) -> tuple[Batch, list[dict]]:
        agent, T, N = self.agent, self.T, self.N
        finished: list[dict] = []
        next_obs, next_start, hidden = self.next_obs, self.next_start, self.hidden
        clock = time.perf_counter
        t_policy = t_env = 0.0
        with torch.inference_mode():
            for t in range(T):
                for k, v in next_obs.items():
                    self.obs[k][t] = v
                self.starts[t] = next_start
                hidden = hidden * (1.0 - next_start).view(1, N, 1)
                if t % self.seq_len == 0:
                    self.hidden_at[t // self.seq_len] = hidden[0]
                t0 = clock()
                logits, values, hidden = agent({k: v[None] for k, v in next_obs.items()}, hidden, torch.zeros(1, N))
                dist = Categorical(logits=logits[0])
                action = dist.sample()
                self.actions[t], self.logp[t], self.values[t] = action, dist.log_prob(action), values[0]
                t1 = clock()
                obs, reward, term, trunc, infos = self.envs.step(action.numpy())
                t_env += clock() - t1
                t_policy += t1 - t0
                done = np.logical_or(term, trunc)
                self.rewards[t] = torch.as_tensor(reward, dtype=torch.float32)
                self.dones[t] = torch.as_tensor(done, dtype=torch.float32)
                extra = None
                if self.intrinsic is not None:
                    extra = self._intrinsic(obs, done, infos)
                    self.rewards_i[t] = torch.as_tensor(extra["intrinsic_reward"], dtype=torch.float32)
                if self.recorder is not None:
                    self.recorder.step(action.numpy(), obs, term, trunc, infos, dist.probs.numpy(),
                                       values[0].numpy(), self.logp[t].numpy(), extra)
                if done.any():
                    finished += env_infos(infos["final_info"], np.flatnonzero(done).tolist())
                next_obs = obs_to_torch(obs)
                next_start = torch.as_tensor(done, dtype=torch.float32)
            _, last_values, _ = agent({k: v[None] for k, v in next_obs.items()},
                                      hidden * (1.0 - next_start).view(1, N, 1), torch.zeros(1, N))
        self.next_obs, self.next_start, self.hidden = next_obs, next_start, hidden
        self.timings = {"env_s": t_env, "policy_s": t_policy}  # of this rollout, for the profile
        batch = Batch(obs=self.obs, starts=self.starts, actions=self.actions, rewards=self.rewards, dones=self.dones,
                      seq_len=self.seq_len, hidden=self.hidden_at, logp=self.logp, values=self.values,
                      last_values=last_values[0], rewards_i=self.rewards_i if self.intrinsic is not None else None)
        return batch, finished

    def _intrinsic(self, obs: dict, done: np.ndarray, infos: dict) -> dict:
        """Intrinsic rewards of this step from the new observations (the final one where an episode ended)."""
        rgb = np.array(obs["rgb"])
        for i in np.flatnonzero(done):
            rgb[i] = infos["final_obs"][i]["rgb"]
        with torch.inference_mode():
            features = self.agent.features(torch.as_tensor(rgb))
        final = infos["final_info"]["record"] if done.any() else None  # StepRecords: objects in any vector env
        inputs = [(final[i] if done[i] else infos["record"][i]).intrinsic_inputs for i in range(len(done))]
        return self.intrinsic(features, inputs, done)

    def close(self) -> None:
        self.envs.close()
        if self.recorder is not None:
            self.recorder.close()
