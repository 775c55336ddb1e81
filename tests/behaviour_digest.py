"""Digests of what the toolkit produces for fixed seeds: recorded episodes and trained weights.

`tests/data/behaviour_digests.json` holds the digests the code made before the layout redesign;
`test_behaviour_digest.py` makes the same recordings and runs again and compares. A recording's
digest covers every decoded value of every episode (header, each step's scalars, frames, policy
outputs, visit grids, summary) but not the wall-clock log times, nor summary fields added after the
digests were written while they hold their default (`dropped_steps`, 0 in a whole file); a run's
digest covers the final parameters bit for bit and every logged loss, but not timings.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

NEWER_SUMMARY_FIELDS = {"dropped_steps": 0}  # added with the integrity work, after the digests
TIMING_COLUMNS = {"env_steps_per_s", "learner_samples_per_s", "replay_samples_per_s", "replay_wait_fraction"}


def _update(h, value) -> None:
    if isinstance(value, np.ndarray):
        h.update(str((value.dtype.str, value.shape)).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, torch.Tensor):
        _update(h, value.detach().cpu().numpy())
    else:
        h.update(json.dumps(value, sort_keys=True, default=str).encode())


def recording_digest(directory: Path) -> str:
    from objnav_data.recording.reader import Recording

    h = hashlib.sha256()
    rec = Recording(directory)
    for ep in sorted(rec.episodes(), key=lambda e: e.record_id):
        _update(h, ep.record_id)
        _update(h, ep.metadata)
        summary = ep.summary and {k: v for k, v in ep.summary.items()
                                  if not (k in NEWER_SUMMARY_FIELDS and v == NEWER_SUMMARY_FIELDS[k])}
        if summary and summary.get("ended_by") == "truncated":
            # an episode cut short: until b893340 a training run left those in flight at its end as
            # .part files without a summary; what the run decided (steps, frames) is hashed as before
            summary = None
        _update(h, summary)
        for name in sorted(ep.steps):
            if name != "log_time_ns":
                _update(h, name)
                _update(h, ep.steps[name])
        for arr in (ep.frames, ep.depth, ep.action_probs, ep.values):
            _update(h, arr if arr is not None else "none")
        for step, counts in ep.visits:
            _update(h, step)
            _update(h, counts)
    return h.hexdigest()


def run_digest(run: Path) -> str:
    h = hashlib.sha256()
    state = torch.load(run / "checkpoints" / "latest.pt", map_location="cpu", weights_only=False)
    for k in sorted(state["agent"]):
        _update(h, k)
        _update(h, state["agent"][k])
    if state.get("rnd") is not None:
        for k in sorted(state["rnd"]):
            _update(h, state["rnd"][k])
    for row in pq.read_table(run / "metrics.parquet").to_pylist():
        _update(h, {k: v for k, v in row.items() if k not in TIMING_COLUMNS and not k.startswith("time_")})
    val = run / "val.parquet"
    if val.exists():
        _update(h, pq.read_table(val).to_pylist())
    return h.hexdigest()
