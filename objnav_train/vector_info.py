"""Single envs' info dicts out of a gymnasium vector env's batched infos (the `_key` masks respected)."""

from __future__ import annotations

import numpy as np


def env_infos(infos: dict, envs: list[int]) -> list[dict]:
    """The info dicts of `envs` at once: one array lookup per key for all of them (numbers as
    Python numbers), so the episodes that end in a step cost one pass over the keys, not one each
    (54 us an ended episode, one by one, in the CPU default's 2-step episodes)."""
    outs: list[dict] = [{} for _ in envs]
    for k, v in infos.items():
        if k.startswith("_"):
            continue
        mask = infos.get(f"_{k}")
        if mask is None:
            sel, rows = range(len(envs)), envs
        else:
            has = mask[envs].tolist()
            sel = [j for j, h in enumerate(has) if h]
            rows = [envs[j] for j in sel]
            if not rows:
                continue
        if isinstance(v, dict):
            values = env_infos(v, rows)
        elif isinstance(v, np.ndarray) and v.dtype != object:
            values = v[rows].tolist()
        else:
            values = [v[i] for i in rows]
        for j, value in zip(sel, values):
            outs[j][k] = value
    return outs
