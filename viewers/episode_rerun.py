"""Log a recorded episode to Rerun: top-down map, first-person frames, reward plots, text.

Everything per step goes out as columns on the `step` sequence timeline and a `wall_time`
timeline (when the step was recorded), one `send_columns` call per entity; the static map once; the blueprint lays the views out explicitly, so the
native and the web viewer show the same layout. Data in AI2-THOR's frame and units: metres, y up,
the floor in the x/z plane; `/world/map` mirrors x because AI2-THOR is left-handed and Rerun
renders right-handed, so the map reads like AI2-THOR's top view (x right, z up).
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from objnav_data.recording.reader import RecordedEpisode

BLUE, ORANGE, GREEN, RED, GOLD = (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (255, 200, 0)
FLOOR_RGB = (215, 215, 215)
FOV_LENGTH = 1.0  # metres: the view wedge drawn on the map (visibilityDistance)


def _grid_layout(meta: dict) -> tuple[np.ndarray, np.ndarray, tuple[float, float], float, tuple[int, int]]:
    rows, cols = int(meta["grid_rows"]), int(meta["grid_cols"])
    cells = np.asarray(meta["reachable_cells"], dtype=np.int64)
    return cells, np.stack([cells // cols, cells % cols], axis=1), (meta["grid_origin_x"], meta["grid_origin_z"]), \
        float(meta["cell_size"]), (rows, cols)


def visit_colours(counts: np.ndarray) -> np.ndarray:
    """(steps, cells, 3) uint8: plasma by log visit count (1 visit dark blue, the most yellow)."""
    from matplotlib import colormaps

    lut = (colormaps["plasma"](np.linspace(0.05, 0.95, 256))[:, :3] * 255).astype(np.uint8)
    top = max(int(counts.max()), 2)
    level = np.clip(np.log(np.maximum(counts, 1)) / np.log(top) * 255, 0, 255).astype(np.uint8)
    return lut[level]


def top_down_eye(meta: dict) -> rrb.EyeControls3D:
    """A camera above the middle of the episode's floor grid, looking down, z up on the screen."""
    _, _, (ox, oz), cell, (rows, cols) = _grid_layout(meta)
    cx, cz = ox + cell * (cols - 1) / 2, oz + cell * (rows - 1) / 2
    height = 1.25 * max(rows, cols) * cell
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[-cx, height, cz - 1e-3],
                             look_target=[-cx, 0.0, cz], eye_up=[0.0, 0.0, 1.0])  # -cx: /world/map mirrors x


def blueprint(ep: RecordedEpisode) -> rrb.Blueprint:
    top_down = top_down_eye(ep.metadata)
    breakdown = ["reward/total", "reward/slack", "reward/success", "reward/geodesic", "reward/explore",
                 "reward/goal_seen", "reward/intrinsic"]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="map (top-down, metres)", origin="/world", eye_controls=top_down,
                                  line_grid=rrb.LineGrid3D(visible=False)),
                rrb.TimeSeriesView(name="reward", origin="/plots", contents=[f"/plots/{p}" for p in breakdown]),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="first-person RGB", origin="/camera"),
                rrb.TimeSeriesView(name="target visible, intrinsic, values", origin="/plots",
                                   contents=["/plots/target_visible", "/plots/intrinsic/**", "/plots/value/**",
                                             "/plots/geodesic_distance"]),
                rrb.Tabs(rrb.TextLogView(name="steps", origin="/log"),
                         rrb.TextDocumentView(name="episode", origin="/episode")),
                row_shares=[3, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="expanded", timeline="step", play_state="following"),  # opens at the last step
        collapse_panels=True,
    )


def episode_text(ep: RecordedEpisode) -> str:
    m, s = ep.metadata, ep.summary
    lines = [f"# {m['episode_id']}", "",
             f"- scene **{m['scene']}**, target **{m['target']}**, split {m['split']}, difficulty {m['difficulty'] or '-'}",
             f"- backend {m['backend']}, policy {m['policy']}, reward {m['reward_scheme']}, noise seed {m['noise_seed']}",
             f"- shortest path {m['shortest_path_length']:.2f} m" if m["has_shortest_path"] else "- no shortest path",
             f"- record {ep.record_id}, {len(ep.steps['step'])} observations, frames {m['width']}x{m['height']} "
             f"({m['image_codec']})", ""]
    if ep.truncated:
        lines.append(f"**TRUNCATED**: the recording was cut after {ep.n_actions_taken} actions "
                     "(killed recorder); showing what it has.")
    if s is not None:
        lines.append(f"**{'SUCCESS' if s['success'] else 'failure'}**, SPL {s['spl']:.3f}, {s['steps']} steps, "
                     f"path {s['path_length']:.2f} m, return {s['return_total']:.2f}, ended by {s['ended_by']}")
    return "\n".join(lines)


def log_static_map(meta: dict, log) -> tuple[np.ndarray, list[float]]:
    """The episode's map, once: floor cells, shortest path, start, target objects; (cell centres, box size)."""
    _, ij, (ox, oz), cell, _ = _grid_layout(meta)
    log("/world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
    # AI2-THOR (Unity) is left-handed and Rerun renders right-handed: mirror x once, above the data,
    # so the map reads as AI2-THOR's top view (x to the right, z up) with the data in AI2-THOR units
    log("/world/map", rr.Transform3D(scale=[-1.0, 1.0, 1.0]), static=True)
    centres = np.stack([ox + ij[:, 1] * cell, np.zeros(len(ij)), oz + ij[:, 0] * cell], axis=1)
    flat = [cell * 0.48, 0.002, cell * 0.48]
    log("/world/map/floor", rr.Boxes3D(centers=centres, half_sizes=[flat] * len(centres), colors=[FLOOR_RGB] * len(centres),
                                   fill_mode="solid"), static=True)
    if meta["shortest_path"]:
        path = np.array([[p["x"], 0.02, p["z"]] for p in meta["shortest_path"]])
        log("/world/map/shortest_path", rr.LineStrips3D([path], colors=[ORANGE], radii=[0.03]), static=True)
    start = meta["start_position"]
    log("/world/map/start", rr.Points3D([[start["x"], 0.05, start["z"]]], colors=[GREEN], radii=[0.12],
                                    labels=["start"]), static=True)
    targets = [t for t in meta["targets"]]
    if targets:
        log("/world/map/targets", rr.Points3D([[t["position"]["x"], t["position"]["y"], t["position"]["z"]] for t in targets],
                                          colors=[GOLD] * len(targets), radii=[0.1] * len(targets),
                                          labels=[t["object_type"] for t in targets]), static=True)
    return centres, flat


def log_episode(ep: RecordedEpisode, stream: rr.RecordingStream) -> None:
    """Everything of one episode into `stream` (its own recording)."""
    meta, steps = ep.metadata, ep.steps
    n = len(steps["step"])
    log = stream.log
    centres, flat = log_static_map(meta, log)
    log("/episode", rr.TextDocument(episode_text(ep), media_type=rr.MediaType.MARKDOWN), static=True)
    if n == 0:
        return
    t = [rr.TimeColumn("step", sequence=np.arange(n)),
         rr.TimeColumn("wall_time", timestamp=steps["log_time_ns"].astype("datetime64[ns]"))]
    xyz = np.stack([steps["x"], np.full(n, 0.05), steps["z"]], axis=1)
    end = xyz[-1]
    log("/world/map/end", rr.Points3D([end], colors=[RED], radii=[0.12], labels=["end"]), static=True)
    # the path so far: one growing strip per step
    strips = [xyz[: k + 1] for k in range(n)]
    stream.send_columns("/world/map/trajectory", indexes=t,
                        columns=[*rr.LineStrips3D.columns(strips=strips).partition([1] * n),
                                 *rr.LineStrips3D.columns(colors=[BLUE] * n, radii=[0.03] * n)])
    stream.send_columns("/world/map/agent", indexes=t,
                        columns=rr.Points3D.columns(positions=xyz, colors=[BLUE] * n, radii=[0.09] * n))
    yaw = np.radians(steps["yaw"])
    half = math.radians(39.5)  # half the horizontal field of view of the challenge camera
    wedges = [np.array([[x + FOV_LENGTH * math.sin(a - half), 0.06, z + FOV_LENGTH * math.cos(a - half)],
                        [x, 0.06, z],
                        [x + FOV_LENGTH * math.sin(a + half), 0.06, z + FOV_LENGTH * math.cos(a + half)]])
              for x, z, a in zip(steps["x"], steps["z"], yaw)]
    stream.send_columns("/world/map/agent/view", indexes=t,
                        columns=[*rr.LineStrips3D.columns(strips=wedges).partition([1] * n),
                                 *rr.LineStrips3D.columns(colors=[(60, 60, 60)] * n, radii=[0.015] * n)])
    # visit counts so far, as a heat map over the visited cells (unvisited ones show the floor)
    counts = ep.counts_per_step()  # (n, reachable cells): the env's counts as recorded
    visited = [np.flatnonzero(c) for c in counts]
    heat = visit_colours(counts)
    stream.send_columns("/world/map/visits", indexes=t, columns=[
        *rr.Boxes3D.columns(centers=np.concatenate([centres[v] + [0, 0.004, 0] for v in visited]),
                            colors=np.concatenate([heat[k][v] for k, v in enumerate(visited)]),
                            half_sizes=np.tile(flat, (sum(len(v) for v in visited), 1))
                            ).partition([len(v) for v in visited]),
        *rr.Boxes3D.columns(fill_mode=["solid"] * n)])
    if ep.frames is not None:
        h, w = ep.frames.shape[1:3]
        rgb = rr.components.ImageFormat(width=w, height=h, color_model="RGB", channel_datatype="U8")
        stream.send_columns("/camera/rgb", indexes=t, columns=rr.Image.columns(
            buffer=ep.frames.reshape(n, -1), format=[rgb] * n))
    if ep.depth is not None:
        h, w = ep.depth.shape[1:3]
        fmt_d = rr.components.ImageFormat(width=w, height=h, color_model="L", channel_datatype="F32")
        stream.send_columns("/camera/depth", indexes=t, columns=rr.DepthImage.columns(
            buffer=ep.depth.reshape(n, -1).view(np.uint8), format=[fmt_d] * n, meter=[1.0] * n))
    acted = steps["action"] >= 0
    ta = [rr.TimeColumn("step", sequence=np.arange(n)[acted]),
          rr.TimeColumn("wall_time", timestamp=steps["log_time_ns"][acted].astype("datetime64[ns]"))]
    for name, values in {"reward/total": steps["reward"], "reward/slack": steps["r_slack"],
                         "reward/success": steps["r_success"], "reward/geodesic": steps["r_geodesic"],
                         "reward/explore": steps["r_explore"], "reward/goal_seen": steps["r_goal_seen"],
                         "reward/intrinsic": steps["r_intrinsic"], "intrinsic/count_bonus": steps["count_bonus"],
                         "intrinsic/delta_bonus": steps["delta_bonus"], "intrinsic/rnd_error": steps["rnd_error"],
                         "intrinsic/ngu_alpha": steps["ngu_alpha"]}.items():
        stream.send_columns(f"/plots/{name}", indexes=ta, columns=rr.Scalars.columns(scalars=values[acted]))
    stream.send_columns("/plots/target_visible", indexes=t,
                        columns=rr.Scalars.columns(scalars=steps["target_visible"].astype(np.float64)))
    geo = steps["geodesic_distance"]
    if np.isfinite(geo).any():
        stream.send_columns("/plots/geodesic_distance", indexes=t, columns=rr.Scalars.columns(scalars=geo))
    if ep.values is not None:
        for k in range(ep.values.shape[1]):
            stream.send_columns(f"/plots/value/head{k}", indexes=ta,
                                columns=rr.Scalars.columns(scalars=ep.values[:, k].astype(np.float64)))
    texts = []
    for k in range(n):
        a = int(steps["action"][k])
        what = (f"{steps['action_name'][k]} {'ok' if steps['last_action_success'][k] else 'FAILED'}, reward "
                f"{steps['reward'][k]:+.3f}" if a >= 0 else "final observation")
        texts.append(f"step {k}: {what}; target {'VISIBLE' if steps['target_visible'][k] else 'not visible'}, "
                     f"cell visits {steps['cell_visits'][k]}, {steps['cells_visited'][k]} cells visited")
    stream.send_columns("/log", indexes=t, columns=rr.TextLog.columns(text=texts, level=["INFO"] * n))


def episode_stream(ep: RecordedEpisode) -> rr.RecordingStream:
    """A fresh recording for one episode, its blueprint sent, its data logged."""
    stream = rr.RecordingStream("objnav", recording_id=ep.record_id)
    stream.send_recording_name(f"{ep.metadata['episode_id']} ({ep.metadata['policy']})")
    return stream
