"""Evaluation the way the study reports it: success and SPL per target type and per difficulty,
train and val side by side with the generalisation gap (train minus val), and success and SPL
against the start's geodesic distance as a curve.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from objnav_data.env import EnvConfig, make_env
from objnav_data.dataset.task import DIFFICULTIES, TARGET_TYPES

from .intervals import unit_mean_ci, wilson


def spread_indices(total: int, n: int | None) -> list[int]:
    """`n` episode indices at even spacing over `total` (all of them when n is None or >= total)."""
    if n is None or n >= total:
        return list(range(total))
    return [int(i) for i in np.floor(np.arange(n) * total / n)]


def evaluate_agent(agent, env_cfg: EnvConfig, episodes: int | None = None, seed: int = 0, greedy: bool = False,
                   record: str | None = None, log=None, indices: list[int] | None = None,
                   policy_name: str = "ppo-eval") -> dict:
    """Run the agent over the env's episodes (all of them, or `episodes` of them spread evenly).

    Episode sets are grouped by scene, so a subset is taken at even spacing over the whole set, never
    its first scenes only. Sampling uses its own generator, so evaluating never moves the training
    run's random state.
    """
    env = make_env(env_cfg)
    gen = torch.Generator().manual_seed(seed)
    indices = spread_indices(len(env.episodes), episodes) if indices is None else list(indices)
    n = len(indices)
    writer = None
    if record:
        from objnav_data.recording.writer import RecordingWriter

        writer = RecordingWriter(record, meta={"evaluation": True})
    rows = []
    was_training = agent.training
    agent.eval()
    try:
        with torch.no_grad():
            for k, index in enumerate(indices):
                obs, info = env.reset(options={"episode_index": index, "noise_seed": seed + index})
                ep = writer.begin(info["episode_start"], obs, info["record"], policy=policy_name, seq=k) if writer else None
                start_geo = info["geodesic_distance"]
                hidden = agent.initial_hidden(1)
                done = False
                while not done:
                    o = {key: torch.as_tensor(np.array(v))[None, None] for key, v in obs.items()}
                    logits, values, hidden = agent(o, hidden, torch.zeros(1, 1))
                    probs = torch.softmax(logits[0, 0], -1)
                    action = int(probs.argmax()) if greedy else int(torch.multinomial(probs, 1, generator=gen))
                    obs, reward, term, trunc, info = env.step(action)
                    done = term or trunc
                    if ep is not None:
                        ep.step(action, obs, info["record"], info.get("episode_end"),
                                {"log_prob": float(torch.log(probs[action])), "action_probs": probs.numpy(),
                                 "values": values[0, 0].numpy()})
                if writer:
                    writer.finished(ep)
                rows.append({"episode_id": info["episode_id"], "scene": info["scene"], "target": info["target"],
                             "difficulty": info["difficulty"], "success": bool(info["success"]),
                             "spl": float(info["spl"]), "episode_length": int(info["episode_length"]),
                             "shortest_path_length": info["shortest_path_length"],
                             "start_geodesic": float(start_geo) if start_geo is not None else float("nan")})
                if log and (k + 1) % 10 == 0:
                    log(f"  {k + 1}/{n} episodes, success so far {np.mean([r['success'] for r in rows]):.3f}")
    finally:
        agent.train(was_training)
        env.close()
        if writer:
            writer.close()
    return {"episodes": len(rows), "success": float(np.mean([r["success"] for r in rows])) if rows else 0.0,
            "spl": float(np.mean([r["spl"] for r in rows])) if rows else 0.0, "rows": rows}


def breakdown_table(rows_by_split: dict[str, list[dict]]) -> pa.Table:
    """Success and SPL per target type and per difficulty, splits side by side, gap = train - val."""
    groups = [("all", "all")] + [("target", t) for t in TARGET_TYPES] + [("difficulty", d) for d in DIFFICULTIES]
    out = {"group": [], "value": []}
    for split in rows_by_split:
        out[f"{split}_episodes"], out[f"{split}_success"], out[f"{split}_spl"] = [], [], []
    for kind, value in groups:
        out["group"].append(kind)
        out["value"].append(value)
        for split, rows in rows_by_split.items():
            sel = [r for r in rows if kind == "all" or r[kind] == value]
            out[f"{split}_episodes"].append(len(sel))
            out[f"{split}_success"].append(float(np.mean([r["success"] for r in sel])) if sel else float("nan"))
            out[f"{split}_spl"].append(float(np.mean([r["spl"] for r in sel])) if sel else float("nan"))
    if "train" in rows_by_split and "val" in rows_by_split:
        out["gap_success"] = [a - b for a, b in zip(out["train_success"], out["val_success"])]
        out["gap_spl"] = [a - b for a, b in zip(out["train_spl"], out["val_spl"])]
    return pa.table(out)


def format_table(table: pa.Table) -> str:
    cols = table.column_names
    lines = ["  ".join(f"{c:>14}" for c in cols)]
    for row in table.to_pylist():
        cells = []
        for c in cols:
            v = row[c]
            cells.append(f"{v:>14.3f}" if isinstance(v, float) and not math.isnan(v) else f"{str(v):>14}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def binned_interval(values: np.ndarray, metric: str) -> tuple[float, float, float]:
    """(mean, low, high) of one distance bin's episodes: success as a rate (Wilson's interval, wide
    at 0 of 4 as it should be), SPL as a mean (t interval within [0, 1]; no interval for one episode)."""
    if metric == "success":
        low, high = wilson(int(values.sum()), len(values))
        return float(values.mean()), low, high
    m, low, high = unit_mean_ci(values)
    return (m, m, m) if math.isnan(low) else (m, low, high)  # one episode: its value, no interval


def distance_curve(rows_by_split: dict[str, list[dict]], out: str | Path, bins: int = 8) -> Path:
    """Success and SPL against the start's geodesic distance (binned), one line per split, PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    everything = np.array([r["start_geodesic"] for rows in rows_by_split.values() for r in rows])
    everything = everything[np.isfinite(everything)]
    edges = np.quantile(everything, np.linspace(0, 1, bins + 1)) if everything.size else np.linspace(0, 1, bins + 1)
    edges = np.unique(edges)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for split, rows in rows_by_split.items():
        d = np.array([r["start_geodesic"] for r in rows])
        for ax, metric in zip(axes, ("success", "spl")):
            v = np.array([r[metric] for r in rows], dtype=float)
            centres, means, below, above = [], [], [], []
            for lo, hi in zip(edges[:-1], edges[1:]):
                sel = (d >= lo) & (d <= hi)
                if sel.sum():
                    m, low, high = binned_interval(v[sel], metric)
                    centres.append((lo + hi) / 2)
                    means.append(m)
                    below.append(m - low)
                    above.append(high - m)
            ax.errorbar(centres, means, yerr=[below, above], marker="o", capsize=3, label=f"{split} (n={len(rows)})")
    for ax, metric in zip(axes, ("success", "SPL")):
        ax.set_xlabel("geodesic distance from the start to the target (m)")
        ax.set_ylabel(metric)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("success and SPL against the start's geodesic distance (95% intervals)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def write_eval(rows_by_split: dict[str, list[dict]], out_dir: str | Path) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = breakdown_table(rows_by_split)
    written = [out_dir / "eval_table.parquet", out_dir / "eval_table.csv"]
    pq.write_table(table, written[0])
    import pyarrow.csv as pacsv

    pacsv.write_csv(table, written[1])
    episodes = pa.Table.from_pylist([{**r, "split": s} for s, rows in rows_by_split.items() for r in rows])
    pq.write_table(episodes, out_dir / "eval_episodes.parquet")
    written.append(out_dir / "eval_episodes.parquet")
    written.append(distance_curve(rows_by_split, out_dir / "eval_success_vs_distance.png"))
    return written
