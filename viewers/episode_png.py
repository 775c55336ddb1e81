"""Static top-down trajectory figures in the study's style, with matplotlib (no Rerun needed).

Floor grid, start as a green dot, end as a red dot, the target as a star, the agent's path in
blue, the shortest path in orange; scene, target, success and SPL in the title. Several
episodes go side by side (for instance two agents on the same episode).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from objnav_data.recording.reader import RecordedEpisode


def _extent(meta: dict) -> list[float]:
    """The floor grid's [x0, x1, z0, z1] in metres."""
    rows, cols, c = int(meta["grid_rows"]), int(meta["grid_cols"]), float(meta["cell_size"])
    ox, oz = meta["grid_origin_x"], meta["grid_origin_z"]
    return [ox - c / 2, ox + (cols - 0.5) * c, oz - c / 2, oz + (rows - 0.5) * c]


def _floor_image(meta: dict) -> tuple[np.ndarray, list[float]]:
    rows, cols = int(meta["grid_rows"]), int(meta["grid_cols"])
    floor = np.zeros(rows * cols, bool)
    floor[np.asarray(meta["reachable_cells"], dtype=np.int64)] = True
    return floor.reshape(rows, cols), _extent(meta)


def draw(ax, ep: RecordedEpisode) -> None:
    meta, steps, summary = ep.metadata, ep.steps, ep.summary
    floor, extent = _floor_image(meta)
    ax.imshow(np.where(floor, 0.93, 0.55), cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent,
              interpolation="nearest")
    c = float(meta["cell_size"])
    ax.set_xticks(np.arange(extent[0], extent[1] + 1e-9, c), minor=True)
    ax.set_yticks(np.arange(extent[2], extent[3] + 1e-9, c), minor=True)
    ax.grid(which="minor", color="white", linewidth=0.3)
    if meta["shortest_path"]:
        sp = np.array([[p["x"], p["z"]] for p in meta["shortest_path"]])
        ax.plot(sp[:, 0], sp[:, 1], color="tab:orange", linewidth=2.2, label="shortest path", zorder=3)
    if len(steps["x"]):
        ax.plot(steps["x"], steps["z"], color="tab:blue", linewidth=1.8, label="agent path", zorder=4)
        ax.plot(steps["x"][-1], steps["z"][-1], "o", color="tab:red", markersize=9, label="end", zorder=6)
    start = meta["start_position"]
    ax.plot(start["x"], start["z"], "o", color="tab:green", markersize=9, label="start", zorder=5)
    for k, t in enumerate(meta["targets"]):
        ax.plot(t["position"]["x"], t["position"]["z"], "*", color="gold", markeredgecolor="black", markersize=16,
                label=meta["target"] if k == 0 else None, zorder=7)
    if summary is None or summary.get("ended_by") == "truncated":
        outcome = f"TRUNCATED after {ep.n_actions_taken} steps"
    else:
        outcome = f"{'success' if summary['success'] else 'failure'}, SPL {summary['spl']:.2f}, {summary['steps']} steps"
    ax.set_title(f"{meta['scene']} - {meta['target']}\n{outcome} ({meta['policy']})", fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")


def save_figure(episodes: list[RecordedEpisode], out: str | Path) -> Path:
    """One panel per episode, side by side (at most 4 per row), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    n = len(episodes)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    extents = [_extent(ep.metadata) for ep in episodes]  # panels as tall as their maps: no empty bands
    aspect = max((e[3] - e[2]) / (e[1] - e[0]) for e in extents)
    height = rows * (4.6 * aspect + 1.3) + 0.4  # the axes are ~4.6 in wide; titles, axis labels, the legend
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, height), squeeze=False, constrained_layout=True)
    for ax, ep in zip(axes.flat, episodes):
        draw(ax, ep)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    seen: dict = {}  # one legend for all panels, below them (each panel's title names its target)
    for ax in axes.flat[:n]:
        for h, label in zip(*ax.get_legend_handles_labels()):
            key = label if label in ("shortest path", "agent path", "end", "start") or n == 1 else "target object"
            seen.setdefault(key, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncols=len(seen), fontsize=9,
               frameon=False)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
