"""A whole recording at a glance (`objnav-view DIR --overview`): success and SPL against the start's
shortest-path distance (one point per episode and the binned mean), success and SPL per target
type and per difficulty, the episode-length histogram, and a table of the episodes; as a PNG and
as a Rerun recording (the table in a dataframe view, the plots on a `start_distance_mm` timeline).
Computed from the recording's index alone: no episode file is decoded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from objnav_data.dataset.task import DIFFICULTIES, TARGET_TYPES
from objnav_data.errors import ObjnavError
from objnav_data.recording.reader import Recording


@dataclass(frozen=True)
class Overview:
    name: str
    rows: list[dict]  # complete episodes of the index, by record id
    distance: np.ndarray  # start's shortest path length, m (NaN where the split has none)
    success: np.ndarray
    spl: np.ndarray
    steps: np.ndarray
    bins: np.ndarray  # distance bin edges
    by_target: dict[str, tuple[float, float, int]]  # success, SPL, episodes
    by_difficulty: dict[str, tuple[float, float, int]]


def overview(directory: str | Path, bins: int = 8) -> Overview:
    rec = Recording(directory)
    rows = [r for r in rec.index.to_pylist() if r["status"] == "complete"]
    if not rows:
        raise ObjnavError(f"{directory}: no complete episodes to summarise; record some or run objnav-data repair")
    distance = np.array([r["shortest_path_length"] if r["shortest_path_length"] is not None else np.nan
                         for r in rows], float)
    success = np.array([r["success"] for r in rows], float)
    spl = np.array([r["spl"] for r in rows], float)
    finite = distance[np.isfinite(distance)]
    edges = np.linspace(0.0, float(finite.max()) + 1e-9, bins + 1) if len(finite) else np.array([0.0, 1.0])

    def group(key: str, values) -> dict:
        out = {}
        for v in values:
            m = np.array([r[key] == v for r in rows])
            if m.any():
                out[v] = (float(success[m].mean()), float(spl[m].mean()), int(m.sum()))
        return out

    return Overview(Path(directory).name, rows, distance, success, spl, np.array([r["steps"] for r in rows]), edges,
                    group("target", TARGET_TYPES), group("difficulty", DIFFICULTIES))


def binned(o: Overview, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres, mean per bin) of `values` against the start distance; NaN for empty bins."""
    idx = np.clip(np.digitize(o.distance, o.bins) - 1, 0, len(o.bins) - 2)
    ok = np.isfinite(o.distance)
    means = np.array([values[ok & (idx == b)].mean() if (ok & (idx == b)).any() else np.nan
                      for b in range(len(o.bins) - 1)])
    return (o.bins[:-1] + o.bins[1:]) / 2, means


def save_overview_png(o: Overview, out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(2, 3, figsize=(16, 9))
    rng = np.random.default_rng(0)
    for a, values, label in ((ax[0, 0], o.success, "success"), (ax[0, 1], o.spl, "SPL")):
        jitter = rng.uniform(-0.03, 0.03, len(values)) if label == "success" else 0.0
        a.scatter(o.distance, values + jitter, s=10, alpha=0.5, label="episodes")
        x, y = binned(o, values)
        a.plot(x, y, "o-", color="tab:red", label="binned mean")
        a.set(xlabel="start shortest path (m)", ylabel=label, title=f"{label} against start distance", ylim=(-0.1, 1.1))
        a.legend(fontsize=8)
    targets = list(o.by_target)
    pos = np.arange(len(targets))
    ax[0, 2].bar(pos - 0.2, [o.by_target[t][0] for t in targets], 0.4, label="success")
    ax[0, 2].bar(pos + 0.2, [o.by_target[t][1] for t in targets], 0.4, label="SPL")
    ax[0, 2].set_xticks(pos, [f"{t} ({o.by_target[t][2]})" for t in targets], rotation=60, ha="right", fontsize=8)
    ax[0, 2].set(title="per target type (episodes)", ylim=(0, 1.15))
    ax[0, 2].legend(fontsize=8, ncols=2, loc="upper center")
    diffs = list(o.by_difficulty)
    pos = np.arange(len(diffs))
    ax[1, 0].bar(pos - 0.2, [o.by_difficulty[d][0] for d in diffs], 0.4, label="success")
    ax[1, 0].bar(pos + 0.2, [o.by_difficulty[d][1] for d in diffs], 0.4, label="SPL")
    ax[1, 0].set_xticks(pos, [f"{d} ({o.by_difficulty[d][2]})" for d in diffs])
    ax[1, 0].set(title="per difficulty (episodes)", ylim=(0, 1.15))
    ax[1, 0].legend(fontsize=8, ncols=2, loc="upper center")
    ax[1, 1].hist(o.steps, bins=min(30, max(5, len(set(o.steps.tolist())))), color="tab:gray")
    ax[1, 1].set(title="episode length", xlabel="steps", ylabel="episodes")
    ax[1, 2].axis("off")
    top = sorted(o.rows, key=lambda r: r["record_id"])[:18]
    table = ax[1, 2].table(cellText=[[r["record_id"][:6], r["episode_id"], r["difficulty"] or "-",
                                      "yes" if r["success"] else "no", f"{r['spl']:.2f}", r["steps"]] for r in top],
                           colLabels=["#", "episode", "difficulty", "success", "SPL", "steps"],
                           colWidths=[0.1, 0.42, 0.14, 0.12, 0.1, 0.1], bbox=[0.0, 0.0, 1.0, 1.0])
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    ax[1, 2].set_title(f"episodes (first {len(top)} of {len(o.rows)})")
    fig.suptitle(f"{o.name}: {len(o.rows)} episodes, success {o.success.mean():.3f}, SPL {o.spl.mean():.3f}")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def overview_blueprint(o: Overview) -> rrb.Blueprint:
    whole = rrb.VisibleTimeRange("start_distance_mm", start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.infinite())  # every episode, wherever the cursor is
    end = int(np.nanmax(o.distance) * 1000) + len(o.rows) + 100 if np.isfinite(o.distance).any() else 1000
    axis = rrb.archetypes.TimeAxis(view_range=rrb.components.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seq=0), end=rrb.TimeRangeBoundary.absolute(seq=end)))

    def plot(name: str, origin: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=origin, time_ranges=whole, axis_x=axis,
                                  axis_y=rrb.ScalarAxis(range=(-0.05, 1.05), zoom_lock=True))

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(plot("success against start distance (mm)", "/distance/success"),
                           plot("SPL against start distance (mm)", "/distance/spl")),
            rrb.Horizontal(rrb.BarChartView(name="success per target (order in 'targets')", origin="/bars/target_success"),
                           rrb.BarChartView(name="success per difficulty (easy, medium, hard)",
                                            origin="/bars/difficulty_success"),
                           rrb.BarChartView(name="episode lengths (steps)", origin="/bars/lengths"),
                           rrb.TextDocumentView(name="targets", origin="/targets")),
            rrb.DataframeView(name="episodes (open one: objnav-view DIR --episode RECORD_ID)", origin="/episodes",
                              query=rrb.archetypes.DataframeQuery(timeline="episode")),
            row_shares=[2, 2, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline="start_distance_mm", play_state="following"),
        collapse_panels=True,
    )


def log_overview(o: Overview, stream: rr.RecordingStream) -> None:
    ok = np.isfinite(o.distance)
    mm = np.round(o.distance[ok] * 1000).astype(np.int64)
    order = np.argsort(mm, kind="stable")
    mm = mm[order] + _tie_offsets(mm[order])  # one episode per time point: Rerun would merge a tie into one
    t = [rr.TimeColumn("start_distance_mm", sequence=mm)]
    for name, values in (("success", o.success), ("spl", o.spl)):
        stream.log(f"/distance/{name}/episodes", rr.SeriesPoints(names=["episodes"], marker_sizes=[3.0]), static=True)
        stream.send_columns(f"/distance/{name}/episodes", indexes=t, columns=rr.Scalars.columns(scalars=values[ok][order]))
        x, y = binned(o, values)
        keep = np.isfinite(y)
        stream.log(f"/distance/{name}/binned", rr.SeriesLines(names=["binned mean"], colors=[(214, 39, 40)]), static=True)
        stream.send_columns(f"/distance/{name}/binned", indexes=[rr.TimeColumn(
            "start_distance_mm", sequence=np.round(x[keep] * 1000).astype(np.int64))],
            columns=rr.Scalars.columns(scalars=y[keep]))
    stream.log("/bars/target_success", rr.BarChart([v[0] for v in o.by_target.values()]), static=True)
    stream.log("/bars/difficulty_success", rr.BarChart([v[0] for v in o.by_difficulty.values()]), static=True)
    counts, edges = np.histogram(o.steps, bins=min(30, max(5, len(set(o.steps.tolist())))))
    stream.log("/bars/lengths", rr.BarChart(counts, abscissa=(edges[:-1] + edges[1:]) / 2), static=True)
    text = "\n".join(f"{k}. **{t}**: success {s:.2f}, SPL {p:.2f} over {n}"
                     for k, (t, (s, p, n)) in enumerate(o.by_target.items()))
    stream.log("/targets", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rows = sorted(o.rows, key=lambda r: r["record_id"])
    te = [rr.TimeColumn("episode", sequence=np.arange(len(rows)))]
    for key in ("success", "spl", "steps", "shortest_path_length"):
        values = np.array([float(r[key]) if r[key] is not None else np.nan for r in rows])
        stream.send_columns(f"/episodes/{key}", indexes=te, columns=rr.Scalars.columns(scalars=values))
    stream.send_columns("/episodes/episode", indexes=te, columns=rr.TextLog.columns(
        text=[f"{r['record_id']} | {r['target']} | {r['difficulty'] or '-'} | {r['ended_by']}" for r in rows]))


def _tie_offsets(sorted_mm: np.ndarray) -> np.ndarray:
    """0, 1, 2, ... millimetres within each run of equal distances (sorted input)."""
    offsets = np.zeros(len(sorted_mm), np.int64)
    for k in range(1, len(sorted_mm)):
        if sorted_mm[k] == sorted_mm[k - 1]:
            offsets[k] = offsets[k - 1] + 1
    return offsets


def overview_stream(o: Overview) -> rr.RecordingStream:
    stream = rr.RecordingStream("objnav", recording_id=f"overview-{o.name}")
    stream.send_recording_name(f"overview of {o.name} ({len(o.rows)} episodes)")
    return stream
