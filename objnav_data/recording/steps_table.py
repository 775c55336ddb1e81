"""Every step of a recording as one Arrow table (no frames), made to be queried and joined.

Each row carries the recording's id and the episode's globally unique id (`episode_uid`, the key
to join with the index across recordings), the episode's split, difficulty and policy, and every
`objnav.Step` scalar. What a step does not have is NULL, not 0: the terminal row's action (it is
the final observation, `terminal = true`), policy outputs of a scripted policy, RND and NGU terms
of a scheme without them. `log_time` is a UTC timestamp. See data/README.md's query cookbook.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyarrow as pa

from objnav_data.recording.reader import STEP_FIELDS, RecordedEpisode, Recording
from objnav_data.recording.schema import difficulty_array, recording_id_of

POLICY_FIELDS = ("log_prob",)  # meaningful only where has_policy
RND_FIELDS = ("rnd_error", "intrinsic_gate")  # only for the RND and NGU schemes
NGU_FIELDS = ("ngu_alpha",)


def _masked(values: np.ndarray, valid: np.ndarray) -> pa.Array:
    return pa.array(values, mask=~valid)


def episode_steps(ep: RecordedEpisode, recording_id: str) -> pa.Table:
    n = len(ep.steps["step"])
    meta = ep.metadata
    scheme = meta.get("reward_scheme", "")
    terminal = ep.steps["action"] < 0
    has_policy = ep.steps["has_policy"].astype(bool)
    constant = {"recording_id": recording_id, "episode_uid": f"{recording_id}/{ep.record_id}",
                "record_id": ep.record_id, "episode_id": meta["episode_id"], "scene": meta["scene"],
                "target": meta["target"], "split": meta["split"], "policy": meta["policy"]}
    columns: dict[str, pa.Array] = {k: pa.array([v] * n, pa.string()) for k, v in constant.items()}
    columns["difficulty"] = difficulty_array([meta.get("difficulty") or None] * n)
    columns["terminal"] = pa.array(terminal)
    for name in STEP_FIELDS:
        values = ep.steps[name]
        if name in ("action", "action_name"):
            columns[name] = _masked(values, ~terminal)
        elif name in POLICY_FIELDS:
            columns[name] = _masked(values, has_policy & ~terminal)
        elif name in RND_FIELDS:
            columns[name] = _masked(values, np.full(n, "rnd" in scheme or "ngu" in scheme) & ~terminal)
        elif name in NGU_FIELDS:
            columns[name] = _masked(values, np.full(n, "ngu" in scheme) & ~terminal)
        elif name == "geodesic_distance":
            columns[name] = _masked(values, np.isfinite(values))
        else:
            columns[name] = pa.array(values)
    columns["log_time"] = pa.array(ep.steps["log_time_ns"], pa.timestamp("ns", tz="UTC"))
    if ep.action_probs is not None:  # per action step; the final observation has none
        probs = [row.tolist() for row in ep.action_probs] + [None] * (n - len(ep.action_probs))
        columns["action_probs"] = pa.array(probs, pa.list_(pa.float32()))
    return pa.table(columns)


def steps_table(recording: Recording, progress: Callable[[int, int], None] | None = None) -> pa.Table:
    """All steps of the recording's readable episodes (damaged files are skipped, see
    `recording.problems`); `progress(k, n)` after each of the index's n episodes read."""
    recording_id = recording_id_of(recording.directory)
    n = len(recording)
    parts = []
    for k, ep in enumerate(recording.episodes(frames=False), 1):
        parts.append(episode_steps(ep, recording_id))
        if progress is not None:
            progress(k, n)
    if not parts:
        return pa.table({"recording_id": pa.array([], pa.string()), "episode_uid": pa.array([], pa.string())})
    return pa.concat_tables(parts, promote_options="default")
