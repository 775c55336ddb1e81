"""One env's info out of a gymnasium vector env's batched infos (the `_key` masks respected)."""

from __future__ import annotations

import numpy as np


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
