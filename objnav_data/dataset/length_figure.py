"""Per-target histograms of shortest path length, one split against another (the study's figure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from objnav_data.dataset.task import TARGET_TYPES

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def plot_lengths(lengths: dict[str, dict[str, np.ndarray]], out: str | Path, bins: int = 30) -> Path:
    """`lengths[split][target]` -> a 3x4 grid of density-normalised histograms, PNG at `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    all_lengths = np.concatenate([a for per in lengths.values() for a in per.values() if a.size])
    edges = np.linspace(0.0, float(np.ceil(all_lengths.max())), bins + 1)
    fig, axes = plt.subplots(3, 4, figsize=(16, 10), sharex=True, constrained_layout=True)
    for ax, target in zip(axes.flat, TARGET_TYPES):
        for colour, (split, per_target) in zip(_COLOURS, lengths.items()):
            values = per_target.get(target, np.empty(0))
            if values.size == 0:
                continue
            ax.hist(values, bins=edges, density=True, histtype="stepfilled", alpha=0.35, color=colour)
            ax.hist(values, bins=edges, density=True, histtype="step", linewidth=1.5, color=colour,
                    label=f"{split} (n={values.size}, median {np.median(values):.2f} m)")
        ax.set_title(target)
        ax.legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("shortest path length (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("density")
    fig.suptitle("RoboTHOR ObjectNav: shortest path length per target type, " + " vs ".join(lengths))
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
