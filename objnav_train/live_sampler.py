"""`LiveSampler`: rollouts of the current policy on live environments (a gymnasium vector env:
all envs in this process, or one process each), into storage allocated once as (T, N, ...)
tensors, handed to the learner as a `Batch`. The policy runs once per step for all envs, under
`torch.inference_mode`. Episode metrics of the rollout come with it; the recorder, when set,
writes every step with the policy's outputs."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch
from torch.distributions import Categorical


from .batch import Batch
from .models import ObjectNavAgent
from .rnd import IntrinsicRewards
from .training_recorder import TrainingRecorder
from .vector_info import env_info


def obs_to_torch(obs: dict) -> dict:
    return {k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()}


class LiveSampler:
    def __init__(self, envs: gym.vector.VectorEnv, agent: ObjectNavAgent, rollout: int, seq_len: int,
                 intrinsic: IntrinsicRewards | None = None, recorder: TrainingRecorder | None = None) -> None:
        self.envs, self.agent, self.intrinsic, self.recorder = envs, agent, intrinsic, recorder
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
        self.envs.reset(seed=seeds)
        self.envs.set_attr("state", state["env_states"])
        self.next_obs, self.next_start, self.hidden = state["next_obs"], state["next_start"], state["hidden"]

    # ----- one rollout -----
    def collect(self) -> tuple[Batch, list[dict]]:
        """T steps of every env under the current policy; (the batch, infos of finished episodes)."""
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
                for i in np.flatnonzero(done):
                    finished.append(env_info(infos["final_info"], int(i)))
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
