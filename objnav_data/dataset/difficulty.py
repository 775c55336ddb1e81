"""Path-length difficulty split of a dataset split (spec section 2).

Thresholds are the 20th and 60th percentiles of `shortest_path_length` over the split,
with numpy's linear interpolation; bins are closed on the left:
easy `< p20`, medium `p20 <= l < p60`, hard `>= p60`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from objnav_data.dataset.task import DIFFICULTIES, TARGET_TYPES


@dataclass(frozen=True)
class Thresholds:
    p20: float
    p60: float


def thresholds(lengths: np.ndarray) -> Thresholds:
    """p20 and p60 of the path lengths of one split."""
    lengths = np.asarray(lengths, dtype=np.float64)
    if lengths.size == 0 or not np.isfinite(lengths).all():
        raise ValueError("difficulty thresholds need a non-empty array of finite path lengths")
    p20, p60 = np.percentile(lengths, [20.0, 60.0], method="linear")
    return Thresholds(float(p20), float(p60))


def assign(lengths: np.ndarray, t: Thresholds) -> np.ndarray:
    """Difficulty index per episode: 0 easy, 1 medium, 2 hard."""
    lengths = np.asarray(lengths, dtype=np.float64)
    return (lengths >= t.p20).astype(np.int8) + (lengths >= t.p60).astype(np.int8)


def difficulty_names(lengths: np.ndarray, t: Thresholds) -> list[str]:
    return [DIFFICULTIES[i] for i in assign(lengths, t)]


def count_table(targets: list[str] | np.ndarray, difficulty: np.ndarray) -> dict[str, dict[str, int]]:
    """{difficulty: {target type: count}} with every difficulty and every target type present."""
    targets = np.asarray(targets)
    counts: dict[str, dict[str, int]] = {}
    for d, name in enumerate(DIFFICULTIES):
        in_bin = targets[difficulty == d]
        counts[name] = {t: int(np.count_nonzero(in_bin == t)) for t in TARGET_TYPES}
    return counts


def target_counts(targets: list[str] | np.ndarray) -> dict[str, int]:
    """{target type: count}, every target type present."""
    targets = np.asarray(targets)
    return {t: int(np.count_nonzero(targets == t)) for t in TARGET_TYPES}


def counts_as_table(counts: dict[str, dict[str, int]]) -> pa.Table:
    """The difficulty x target table as Arrow: one row per difficulty, one column per target."""
    rows = list(counts)
    columns = {"difficulty": pa.array(rows, pa.string())}
    for t in TARGET_TYPES:
        columns[t] = pa.array([counts[r][t] for r in rows], pa.int64())
    columns["total"] = pa.array([sum(counts[r].values()) for r in rows], pa.int64())
    return pa.table(columns)
