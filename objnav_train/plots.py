"""Training curves: a 64-window rolling mean of per-update metrics with a 95% band, and the
validation points of the checkpoints (spec section 6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from objnav_data.errors import ObjnavError

PANELS = (("success", "success"), ("spl", "SPL"), ("return", "episode return"), ("episode_length", "episode length"),
          ("loss_value", "value loss"), ("entropy", "policy entropy"))
# replay runs (objnav-train --source replay): the learner's view, and the val points
REPLAY_PANELS = {"bc": (("success", "val success"), ("spl", "val SPL"), ("loss_bc", "BC loss"),
                        ("accuracy", "action accuracy"), ("entropy", "policy entropy"),
                        ("learner_samples_per_s", "learner samples/s")),
                 "ppo": (("success", "val success"), ("spl", "val SPL"), ("loss_policy", "policy loss"),
                         ("clip_fraction", "clip fraction (staleness)"), ("approx_kl", "approx KL to the recording policy"),
                         ("loss_value", "value loss"))}


def rolling(values: np.ndarray, window: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95% half-width over the last `window` finite values at each point."""
    means, half = np.full(len(values), np.nan), np.full(len(values), np.nan)
    for i in range(len(values)):
        w = values[max(0, i - window + 1):i + 1]
        w = w[np.isfinite(w)]
        if w.size:
            means[i] = w.mean()
            half[i] = 1.96 * w.std(ddof=1) / np.sqrt(w.size) if w.size > 1 else 0.0
    return means, half


def plot_run(run: str | Path, out: str | Path | None = None, window: int = 64) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run)
    metrics = run / "metrics.parquet"
    if not metrics.exists():
        raise ObjnavError(f"{run}: no metrics.parquet (not a training run directory?)")
    try:
        rows = pq.read_table(metrics).to_pydict()
        val = pq.read_table(run / "val.parquet").to_pydict() if (run / "val.parquet").exists() else None
    except Exception as exc:  # a cut or foreign file: pyarrow raises several kinds
        raise ObjnavError(f"{run}: its metrics do not read ({type(exc).__name__}: {str(exc).splitlines()[0][:120]}); "
                          "a training run rewrites them at its next checkpoint") from None
    if "env_steps" not in rows:
        raise ObjnavError(f"{run}/metrics.parquet: not a training run's metrics (no env_steps column)")
    x = np.array(rows["env_steps"], dtype=float)
    replay = "replay_pass" in rows
    panels = REPLAY_PANELS["bc" if "loss_bc" in rows else "ppo"] if replay else PANELS
    fig, axes = plt.subplots(2, 3, figsize=(15, 7.5), constrained_layout=True)
    marker = "o" if len(x) < 20 else None  # a short run's updates as points too: a lone one draws no line
    for ax, (key, label) in zip(axes.flat, panels):
        has_val = val is not None and key in ("success", "spl")
        if key not in rows and not has_val:
            ax.axis("off")
            continue
        if key in rows:
            v = np.array(rows[key], dtype=float)
            m, h = rolling(v, window)
            ax.plot(x, m, color="tab:blue", marker=marker, markersize=4, label=f"train ({window}-update rolling mean)")
            ax.fill_between(x, m - h, m + h, color="tab:blue", alpha=0.25, label="95% band")
        if has_val:
            ax.plot(val["env_steps"], val[key], "o-", color="tab:orange", label="val (checkpoints)")
        ax.set_title(label)
        ax.set_xlabel("recorded steps consumed" if replay else "environment steps")
        ax.grid(alpha=0.3)
    series: dict = {}  # every series once, below the panels (a replay run's first panel has the val points only)
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            series.setdefault(label, handle)
    if series:
        fig.legend(list(series.values()), list(series), loc="outside lower center", ncols=len(series), fontsize=9)
    fig.suptitle(f"training curves: {run.name}")
    out = Path(out) if out else run / "training_curves.png"
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
