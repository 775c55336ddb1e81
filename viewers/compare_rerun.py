"""Several agents on the same dataset episode in one Rerun recording (`objnav-view A B --compare`):
one top-down map with every agent's trajectory in its own colour and labelled with its name,
their first-person frames side by side, and their rewards, returns and intrinsic terms in shared
plots, all synced on `step`. This is how the study shows what an exploration bonus changes.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from objnav_data.errors import ObjnavError
from objnav_data.recording.reader import RecordedEpisode
from viewers.episode_rerun import log_static_map, top_down_eye

AGENT_COLOURS = [(31, 119, 180), (214, 39, 40), (148, 103, 189), (44, 160, 44), (140, 86, 75), (227, 119, 194),
                 (127, 127, 127), (188, 189, 34)]


def agent_names(episodes: list[RecordedEpisode]) -> list[str]:
    """Each episode's agent: its recording directory's name, else its policy; made unique."""
    names, seen = [], {}
    for ep in episodes:
        folder = Path(ep.path).parent
        name = folder.parent.name if folder.name == "episodes" else ep.metadata["policy"]
        seen[name] = seen.get(name, 0) + 1
        names.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return names


def check_comparable(episodes: list[RecordedEpisode]) -> None:
    """A comparison is of one dataset episode: the same id, scene and target in every file."""
    if len(episodes) < 2:
        raise ObjnavError("--compare needs two or more episodes (files, or --episode ID over several recordings)")
    first = episodes[0].metadata
    for ep in episodes[1:]:
        m = ep.metadata
        if (m["episode_id"], m["scene"], m["target"]) != (first["episode_id"], first["scene"], first["target"]):
            raise ObjnavError(f"--compare shows one dataset episode run by several agents; {ep.path} is "
                              f"{m['episode_id']} ({m['scene']}, {m['target']}), {episodes[0].path} is "
                              f"{first['episode_id']}; pick the same episode with --episode ID")


def compare_blueprint(episodes: list[RecordedEpisode], names: list[str]) -> rrb.Blueprint:
    frames = [rrb.Spatial2DView(name=f"{n}: first-person RGB", origin=f"/camera/{n}") for n in names]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name=f"{episodes[0].metadata['episode_id']}: {', '.join(names)}", origin="/world",
                                  eye_controls=top_down_eye(episodes[0].metadata),
                                  line_grid=rrb.LineGrid3D(visible=False)),
                rrb.TimeSeriesView(name="reward", origin="/plots/reward"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Grid(*frames),
                rrb.TimeSeriesView(name="return so far", origin="/plots/return"),
                rrb.TimeSeriesView(name="intrinsic reward", origin="/plots/intrinsic"),
                row_shares=[3, 1, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="expanded", timeline="step", play_state="following"),
        collapse_panels=True,
    )


def comparison_stream(episodes: list[RecordedEpisode], names: list[str]) -> rr.RecordingStream:
    stream = rr.RecordingStream("objnav", recording_id=f"compare-{episodes[0].metadata['episode_id']}")
    stream.send_recording_name(f"{episodes[0].metadata['episode_id']}: {' vs '.join(names)}")
    return stream


def log_comparison(episodes: list[RecordedEpisode], names: list[str], stream: rr.RecordingStream) -> None:
    log_static_map(episodes[0].metadata, stream.log)
    for ep, name, colour in zip(episodes, names, itertools.cycle(AGENT_COLOURS)):
        steps = ep.steps
        n = len(steps["step"])
        if n == 0:
            continue
        t = [rr.TimeColumn("step", sequence=np.arange(n))]
        xyz = np.stack([steps["x"], np.full(n, 0.05), steps["z"]], axis=1)
        base = f"/world/map/agents/{name}"
        strips = [xyz[: k + 1] for k in range(n)]
        stream.send_columns(f"{base}/trajectory", indexes=t,
                            columns=[*rr.LineStrips3D.columns(strips=strips).partition([1] * n),
                                     *rr.LineStrips3D.columns(colors=[colour] * n, radii=[0.03] * n)])
        stream.send_columns(f"{base}/agent", indexes=t, columns=rr.Points3D.columns(
            positions=xyz, colors=[colour] * n, radii=[0.1] * n, labels=[name] * n))
        s = ep.summary
        outcome = "truncated" if s is None else ("success" if s["success"] else "failure") + f", SPL {s['spl']:.2f}"
        stream.log(f"{base}/end", rr.Points3D([xyz[-1]], colors=[colour], radii=[0.13],
                                              labels=[f"{name}: {outcome}"]), static=True)
        if ep.frames is not None:
            h, w = ep.frames.shape[1:3]
            fmt = rr.components.ImageFormat(width=w, height=h, color_model="RGB", channel_datatype="U8")
            stream.send_columns(f"/camera/{name}/rgb", indexes=t,
                                columns=rr.Image.columns(buffer=ep.frames.reshape(n, -1), format=[fmt] * n))
        acted = steps["action"] >= 0
        ta = [rr.TimeColumn("step", sequence=np.arange(n)[acted])]
        series = {"reward": steps["reward"][acted], "return": np.cumsum(steps["reward"][acted]),
                  "intrinsic": steps["r_intrinsic"][acted]}
        for plot, values in series.items():
            path = f"/plots/{plot}/{name}"
            stream.log(path, rr.SeriesLines(colors=[colour], names=[name]), static=True)
            stream.send_columns(path, indexes=ta, columns=rr.Scalars.columns(scalars=values))
