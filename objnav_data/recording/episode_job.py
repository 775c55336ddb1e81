"""One episode of a recording, from its seeds alone: what every record worker (a local process
or a Ray actor, on any machine) runs, so a re-run writes the same file."""

from __future__ import annotations

import numpy as np

from objnav_data.env.policies import make_policy
from objnav_data.recording.writer import RecordingWriter


def noise_seed(seed: int, k: int) -> int:
    return int(np.random.default_rng([seed, k]).integers(2**31 - 1))


def record_episode(config, env, writer: RecordingWriter, seq: int, k: int) -> dict:
    """Episode `k` of the env's set as the recording's `seq`-th (`config`: a RecordConfig), and its
    index row. The motion noise and the policy's generator are seeded per episode from (seed, seq)."""
    obs, info = env.reset(options={"episode_index": k, "noise_seed": noise_seed(config.seed, seq)})
    policy = make_policy(config.policy, seed=noise_seed(config.seed + 1, seq))
    episode = writer.begin(info["episode_start"], obs, info["record"], policy=config.policy, seq=seq,
                           seed=config.seed)
    done = False
    while not done:
        action = policy(env)
        obs, reward, terminated, truncated, info = env.step(action)
        done = episode.step(action, obs, info["record"], info.get("episode_end"))
    return writer.finished(episode)
