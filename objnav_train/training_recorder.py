"""`TrainingRecorder`: every rollout step of every vector-env worker into a recording, with the
policy's outputs (log-prob, action probabilities, values, intrinsic terms)."""

from __future__ import annotations

import sys

import numpy as np

from objnav_data.recording.episode_writer import EpisodeWriter
from objnav_data.recording.options import RecorderOptions
from objnav_data.recording.writer import RecordingWriter


class TrainingRecorder:
    def __init__(self, directory: str, meta: dict, writer: str = "process") -> None:
        """`writer`: where the files are made (`RecorderOptions.writer`): a child process by default,
        as frames in training are small (bench/train_record_speed.py)."""
        self.writer = RecordingWriter(directory, RecorderOptions(writer=writer), meta={"command": sys.argv, **meta})
        self.writer.start()  # made before the envs: a writer process's child starts while they are
        self.episodes: list[EpisodeWriter] = []
        self.seq = 0

    def _begin(self, obs: dict, i: int, infos: dict) -> EpisodeWriter:
        ep = self.writer.begin(infos["episode_start"][i], _own(obs, i), infos["record"][i], policy="ppo", seq=self.seq)
        self.seq += 1
        return ep

    def start(self, obs: dict, infos: dict) -> None:
        self.episodes = [self._begin(obs, i, infos) for i in range(len(obs["goal"]))]

    def step(self, actions, obs, term, trunc, infos, probs, values, logp, extra=None) -> None:
        """One vector-env step: every env's outcome (the final observation where an episode ended,
        whose next episode then starts from this step's observation)."""
        done = np.logical_or(term, trunc)
        records, ends = list(infos["record"]), [None] * len(done)
        kept = {k: np.array(v) for k, v in obs.items()}  # the vector env reuses its arrays at the next step
        if done.any():
            final, final_obs = infos["final_info"], infos["final_obs"]
            for i in np.flatnonzero(done):
                records[i], ends[i] = final["record"][i], final["episode_end"][i]
                for k, v in kept.items():
                    v[i] = final_obs[i][k]
        for v in kept.values():  # no one else holds them: the writer keeps them as they are
            v.flags.writeable = False
        policy = {"log_prob": np.array(logp), "action_probs": np.array(probs), "values": np.array(values),
                  **({k: np.array(v) for k, v in extra.items()} if extra is not None else {})}
        self.writer.step_all(self.episodes, actions, kept, records, ends, policy)
        for i in np.flatnonzero(done):
            self.writer.finished(self.episodes[i])
            self.episodes[i] = self._begin(obs, i, infos)

    def close(self) -> None:
        """The episodes in flight ended as truncated ones (their steps kept), then the index."""
        try:
            self.writer.end_in_flight(self.episodes)
        finally:
            self.writer.close()


def _own(obs: dict, i: int) -> dict:
    """Env i's observation, copied: an in-process vector env reuses its arrays at the next step,
    and the writer keeps an observation until the step after it. The copies are made read-only (no
    one else holds them), so the writer thread keeps them as they are instead of copying again."""
    out = {k: np.array(v[i]) for k, v in obs.items()}
    for a in out.values():
        a.flags.writeable = False
    return out
