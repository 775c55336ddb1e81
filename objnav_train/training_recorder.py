"""`TrainingRecorder`: every rollout step of every vector-env worker into a recording, with the
policy's outputs (log-prob, action probabilities, values, intrinsic terms)."""

from __future__ import annotations

import sys

import numpy as np

from objnav_data.recording.writer import EpisodeWriter, RecordingWriter



class TrainingRecorder:
    def __init__(self, directory: str, meta: dict) -> None:
        self.writer = RecordingWriter(directory, meta={"command": sys.argv, **meta})
        self.episodes: list[EpisodeWriter] = []
        self.seq = 0

    def _begin(self, obs: dict, i: int, infos: dict) -> EpisodeWriter:
        ep = self.writer.begin(infos["episode_start"][i], _own(obs, i), infos["record"][i], policy="ppo", seq=self.seq)
        self.seq += 1
        return ep

    def start(self, obs: dict, infos: dict) -> None:
        self.episodes = [self._begin(obs, i, infos) for i in range(len(obs["goal"]))]

    def step(self, actions, obs, term, trunc, infos, probs, values, logp, extra=None) -> None:
        for i, ep in enumerate(self.episodes):
            out = {"log_prob": float(logp[i]), "action_probs": probs[i], "values": values[i]}
            if extra is not None:
                out.update({k: float(v[i]) for k, v in extra.items()})
            if term[i] or trunc[i]:  # the final observation; the next episode starts in the same step
                final = infos["final_info"]
                ep.step(int(actions[i]), infos["final_obs"][i], final["record"][i], final["episode_end"][i], out)
                self.writer.finished(ep)
                self.episodes[i] = self._begin(obs, i, infos)
            else:
                ep.step(int(actions[i]), _own(obs, i), infos["record"][i], None, out)

    def close(self) -> None:
        for ep in self.episodes:
            ep.abort()  # episodes in flight stay as readable .part files
        self.writer.close()


def _own(obs: dict, i: int) -> dict:
    """Env i's observation, copied: an in-process vector env reuses its arrays at the next step,
    and the writer keeps an observation until the step after it. The copies are made read-only (no
    one else holds them), so the writer thread keeps them as they are instead of copying again."""
    out = {k: np.array(v[i]) for k, v in obs.items()}
    for a in out.values():
        a.flags.writeable = False
    return out
