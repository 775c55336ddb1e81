"""Behaviour cloning's pieces as pure functions: inflection weighting (Wijmans et al. 2019) and
the weighted cross-entropy of recorded actions."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch

from objnav_data.recording.reader import RecordingError, read_episode


def inflection_points(actions: np.ndarray) -> np.ndarray:
    """Steps whose action differs from the previous one, and the first step (none to repeat)."""
    change = np.ones(len(actions), bool)
    change[1:] = actions[1:] != actions[:-1]
    return change


def inflection_weights(actions: np.ndarray, coefficient: float) -> np.ndarray:
    """`coefficient` at inflection points, 1 elsewhere (inflection weighting, Wijmans et al. 2019)."""
    return np.where(inflection_points(actions), np.float32(coefficient), np.float32(1.0))


def inflection_coefficient(files: tuple[Path, ...], log: Callable[[str], None] | None = None) -> tuple[float, int, int]:
    """(N / n_I, N, n_I) over the dataset: N steps, n_I inflection points."""
    n = n_i = 0
    for k, path in enumerate(files):
        try:
            ep = read_episode(path, frames=False)
        except RecordingError:  # damaged since indexed: the replay stream skips it too, and says so
            continue
        a = ep.steps["action"][: ep.n_actions_taken]
        n += len(a)
        n_i += int(np.count_nonzero(inflection_points(a)))
        if log and (k + 1) % 500 == 0:
            log(f"  counting inflections: {k + 1}/{len(files)} episodes")
    return (n / max(n_i, 1)), n, n_i


def bc_loss(logits: torch.Tensor, actions: torch.Tensor, weights: torch.Tensor, mask: torch.Tensor) -> dict:
    """Weighted cross-entropy of the recorded actions over unmasked steps; accuracy for the log."""
    ce = torch.nn.functional.cross_entropy(logits.flatten(0, 1), actions.flatten(), reduction="none")
    w = (weights * mask).flatten()
    loss = (ce * w).sum() / w.sum().clamp_min(1e-8)
    with torch.no_grad():
        m = mask.flatten()
        acc = ((logits.flatten(0, 1).argmax(-1) == actions.flatten()).float() * m).sum() / m.sum().clamp_min(1.0)
        ent = (torch.distributions.Categorical(logits=logits.flatten(0, 1)).entropy() * m).sum() / m.sum().clamp_min(1.0)
    return {"total": loss, "bc": loss, "accuracy": acc, "entropy": ent}
