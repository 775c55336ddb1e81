"""One episode's MCAP file (`EpisodeWriter`), as the recorder makes it wherever it runs: inline, on
the writer thread, or in the writer process's child. Step t of a file holds the observation the
policy saw (frame, pose, flags) and, when an action followed, the action, the policy's outputs and
the reward it earned; the last step (t = T) is the final observation, with action -1.

Crash safety: a file is written as `episodes/.NAME.mcap.part` and renamed to `NAME.mcap` when
the episode ends. Every `flush_every` steps the writer closes the current chunk (the first holds
the episode's header too) and flushes it to the OS, so a killed process (even SIGKILL) loses at
most the last `flush_every` steps of the episode in flight; the reader recovers the rest.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord
from objnav_data.recording import schema as rs
from objnav_data.recording.episode_messages import (SceneParts, channel_records, config_json, encode_image,
                                                    encode_raw_image, grid_messages, pose_bytes, quat_yaw_pitch,
                                                    stamp, stamped_tail)
from objnav_data.recording.mcap_write import McapWriter
from objnav_data.recording.options import COMPRESSIONS, RecorderOptions
from objnav_data.recording.schema import BREAKDOWN_FIELDS


class EpisodeWriter:
    """One episode's MCAP file; `step()` after every env step, done when it returns True."""

    def __init__(self, directory: Path, record_id: str, start: EpisodeStart, obs: dict, first: StepRecord,
                 policy: str, options: RecorderOptions, seed: int = 0, scene_headers: dict | None = None) -> None:
        """`scene_headers`: a dict the episodes of one recording share, for `_scene_parts`."""
        self.directory, self.record_id, self.options, self.start = directory, record_id, options, start
        self.policy = policy
        self.action_names = start.config.action_names
        folder = os.fspath(directory)  # paths as strings: pathlib's joins took ~30 us an episode
        self.final = os.path.join(folder, episode_file_name(record_id))
        self.part = os.path.join(folder, part_file_name(record_id))
        self._file = open(self.part, "wb", buffering=0)
        self._w = McapWriter(self._file, compression=COMPRESSIONS[options.compression])  # chunks cut by flush()
        schemas, channels, self._channels = channel_records(options.image_codec, bool(start.config.depth))
        self._w.add_records(schemas, channels)
        self.bytes: int | None = None  # the finished file's size, once it is written
        self.t = 0
        self._shared = self._scene_parts({} if scene_headers is None else scene_headers)
        self._cells = self._shared.cells
        self.counts = np.zeros(len(self._cells), np.uint16)  # the env's visit counts, as its records give them
        self._counts_image = np.zeros(start.grid.shape, np.uint16)
        self._counts_flat = self._counts_image.reshape(-1)  # a view: 5 us to fill, against 25 through `.flat`
        self.return_intrinsic = 0.0
        self._end = self._last = None
        now = time.time_ns()
        self._write_start(now, seed)
        self._pending = (obs, first)
        self.counts[first.cell] = first.cell_visits

    # ----- low level -----
    def _put(self, topic: str, msg, t_ns: int) -> None:
        """Write a protobuf message (or its serialized bytes, or their parts) on one of `topics()`."""
        data = msg if isinstance(msg, (bytes, tuple)) else msg.SerializeToString()
        self._w.add_message(self._channels[topic], t_ns, data, t_ns, self.t)

    def _scene_parts(self, cache: dict) -> SceneParts:
        """This episode's scene's `SceneParts`, made once per recording (`cache` is its)."""
        s, cfg, codec = self.start, self.start.config, self.options.image_codec
        hit = cache.get(id(s.grid))
        if hit is not None and hit[0] is s.grid and hit[1] == (cfg, codec):
            return hit[2]
        g = s.grid
        cells = (g.ij[:, 0] * g.shape[1] + g.ij[:, 1]).astype(np.int64)
        cells.flags.writeable = False
        m = rs.EpisodeStart(
            backend=cfg.sim, width=cfg.width, height=cfg.height, action_names=list(self.action_names),
            reward_scheme=cfg.reward.scheme, image_codec=codec, grid_origin_x=g.origin[0],
            grid_origin_z=g.origin[1], cell_size=g.cell, grid_rows=g.shape[0],
            grid_cols=g.shape[1], reachable_cells=cells.tolist(), n_grid=g.n_grid,
            env_config_json=config_json(cfg), depth=bool(cfg.depth))
        floor = np.zeros(g.shape, np.uint8)
        floor.flat[cells] = 255
        grid, image = grid_messages(s, floor, "reachable")
        visits, visits_image = grid_messages(s, np.zeros(g.shape, np.uint16), "visits")
        visits.ClearField("data")
        visits_image.ClearField("data")
        parts = SceneParts(m.SerializeToString(), grid.SerializeToString(), image.SerializeToString(),
                           visits.SerializeToString(), visits_image.SerializeToString(), cells)
        if len(cache) >= 64:  # a recording over many scenes: keep the recent ones
            cache.clear()
        cache[id(s.grid)] = (s.grid, (cfg, codec), parts)  # the grid held: its id stays its own
        return parts

    def _write_start(self, t_ns: int, seed: int) -> None:
        s, ep = self.start, self.start.episode
        m = rs.EpisodeStart(
            record_id=self.record_id, episode_id=ep.id, scene=ep.scene, target=ep.object_type,
            split=ep.split, start_yaw=ep.initial_orientation, start_horizon=s.start_horizon,
            shortest_path_length=ep.shortest_path_length or 0.0,
            has_shortest_path=ep.shortest_path_length is not None, difficulty=s.difficulty or "",
            noise_seed=s.noise_seed, policy=self.policy, seed=seed)
        m.start_position.x, m.start_position.y, m.start_position.z = ep.initial_position
        for p in ep.shortest_path or ():
            m.shortest_path.add(x=p[0], y=p[1], z=p[2])
        poses = PosesInFrame(frame_id="world")
        for obj in s.targets:
            x, y, z = obj.position
            t = m.targets.add(object_id=obj.object_id, object_type=obj.object_type)
            t.position.x, t.position.y, t.position.z = x, y, z
            p = poses.poses.add()
            p.position.x, p.position.y, p.position.z = x, y, z
            p.orientation.w = 1.0
        shared, st = self._shared, stamp(t_ns)
        self._put("/objnav/episode", shared.episode_start + m.SerializeToString(), t_ns)
        self._put("/map/floor", shared.floor + st, t_ns)
        self._put("/map/floor_image", shared.floor_image + st, t_ns)
        self._put("/map/targets", poses.SerializeToString() + st, t_ns)
        # no chunk of its own: the header goes with the first steps' (a chunk's CRCs, index, compression and
        # write are ~50 us of Python, a tenth of a short episode's); a kill before that chunk loses no more than
        # the episode's first steps, which a header alone would not have saved

    def _write_visits(self, t_ns: int) -> None:
        self._counts_flat[self._cells] = self.counts
        counts, st = self._counts_image.tobytes(), stamp(t_ns)
        self._put("/map/visits", self._shared.visits + stamped_tail(Grid, st, counts), t_ns)
        self._put("/map/visits_image", self._shared.visits_image + stamped_tail(RawImage, st, counts), t_ns)

    def _write_step(self, obs: dict, rec: StepRecord, action: int, outcome: StepRecord | None,
                    policy_out: dict | None, done: bool, t_ns: int) -> None:
        x, y, z = rec.position
        yaw, horizon = float(rec.rotation), float(rec.horizon)
        codec, st = self.options.image_codec, stamp(t_ns)
        self._put("/camera/rgb", encode_image(obs["rgb"], codec, self.options.jpeg_quality, t_ns, st), t_ns)
        if "depth" in obs:
            depth = encode_raw_image(np.asarray(obs["depth"][..., 0], dtype="<f4"), "32FC1", t_ns, stamp_bytes=st)
            self._put("/camera/depth", depth, t_ns)
        # the camera: yaw, then the horizon
        self._put("/agent/pose", pose_bytes(x, y, z, quat_yaw_pitch(yaw, horizon), st), t_ns)
        fields = dict(step=self.t, action=action, action_name=self.action_names[action] if action >= 0 else "",
                      target_visible=bool(rec.target_visible), target_seen=bool(rec.target_seen),
                      cell=int(rec.cell), cell_visits=int(rec.cell_visits),
                      cells_visited=int(rec.cells_visited), x=x, y=y, z=z, yaw=yaw, horizon=horizon,
                      path_length=float(rec.path_length),
                      geodesic_distance=float(rec.geodesic_distance) if rec.geodesic_distance is not None
                      else math.nan, done=done)
        if outcome is not None:  # the action taken from this observation and what it earned
            n_grid, breakdown = outcome.n_grid, outcome.reward_breakdown
            fields.update({name: breakdown[key] for key, name in BREAKDOWN_FIELDS.items()},
                          reward=float(outcome.reward), last_action_success=bool(outcome.last_action_success),
                          count_bonus=1.0 / (outcome.cell_visits * n_grid),
                          delta_bonus=(1.0 / n_grid) if outcome.cell_visits == 1 else 0.0)
            if outcome.intrinsic_inputs is not None:
                fields["intrinsic_gate"] = outcome.intrinsic_inputs["gate"]
        if policy_out:
            fields["has_policy"] = True
            if "log_prob" in policy_out:
                fields["log_prob"] = float(policy_out["log_prob"])
            if "action_probs" in policy_out:
                fields["action_probs"] = np.asarray(policy_out["action_probs"], np.float32).tolist()
            if "values" in policy_out:
                fields["values"] = np.asarray(policy_out["values"], np.float32).ravel().tolist()
            for key in ("rnd_error", "ngu_alpha"):
                if key in policy_out:
                    fields[key] = float(policy_out[key])
            if "intrinsic_reward" in policy_out:
                fields["r_intrinsic"] = float(policy_out["intrinsic_reward"])
                self.return_intrinsic += fields["r_intrinsic"]
        s = rs.Step(**fields)
        self._put("/objnav/step", s, t_ns)

    # ----- API -----
    def step(self, action: int, obs: dict, record: StepRecord, end: EpisodeEnd | None = None,
             policy_out: dict | None = None) -> bool:
        """Record the pending observation with `action` and its outcome (`record`, the env's record
        of the observation the action led to; `end` when the episode ended); True when done."""
        t_ns = time.time_ns()
        prev_obs, prev = self._pending
        self._write_step(prev_obs, prev, int(action), record, policy_out, False, t_ns)
        self.t += 1
        self.counts[record.cell] = record.cell_visits
        self._pending = (obs, record)
        done = end is not None
        if self.t % self.options.visits_every == 0 and not done:
            self._write_visits(t_ns)
        if done:
            self._end, self._last = end, record
            self._finish(obs, record, end, t_ns)
            return True
        if self.t % self.options.flush_every == 0:
            self._w.flush()
        return False

    def _finish(self, obs: dict, record: StepRecord, end: EpisodeEnd, t_ns: int) -> None:
        self._write_step(obs, record, -1, None, None, True, t_ns)
        self._write_visits(t_ns)
        summary = rs.summary_message(success=end.success, spl=end.spl, path_length=record.path_length,
                                     steps=end.episode_length, return_total=end.return_total,
                                     return_intrinsic=self.return_intrinsic, ended_by=end.ended_by,
                                     shortest_path_length=end.shortest_path_length,
                                     cells_visited=record.cells_visited, target_seen=record.target_seen)
        self._put("/objnav/summary", summary, t_ns)
        self.summary = summary
        self._w.finish()
        self._file.close()  # the file is whole: name it
        os.replace(self.part, self.final)
        self.bytes = self._w.bytes_written

    def abort(self) -> None:
        """Leave the file as a truncated `.part` (what a crash would leave), flushed."""
        try:
            self._w.flush()
            self._file.close()
        except (OSError, ValueError):
            pass

    def index_row(self) -> dict:
        return index_row(self.record_id, self.start, self.policy, self._end, self._last, self.bytes)


def batch_row(batch: dict | None, i: int) -> dict | None:
    """Row i of a dict of arrays with a row per episode (`RecordingWriter.step_all`'s), as one
    episode's observation or policy outputs; None for none."""
    return {k: v[i] for k, v in batch.items()} if batch else None


def episode_file_name(record_id: str) -> str:
    return f"{record_id}.mcap"


def part_file_name(record_id: str) -> str:
    """The file of an episode in flight, renamed to `episode_file_name` when it ends."""
    return f".{episode_file_name(record_id)}.part"


def index_row(record_id: str, start: EpisodeStart, policy: str, end: EpisodeEnd, last: StepRecord,
              n_bytes: int | None = None) -> dict:
    """A finished episode's index row, from its start, its end and its last step's record (the
    values its summary message holds); `bytes` None until the file is written."""
    ep = start.episode
    return {"record_id": record_id, "episode_id": ep.id, "scene": ep.scene, "target": ep.object_type,
            "split": ep.split, "difficulty": start.difficulty, "policy": policy, "backend": start.config.sim,
            "steps": int(end.episode_length), "success": bool(end.success), "spl": float(end.spl),
            "path_length": float(last.path_length), "shortest_path_length": ep.shortest_path_length,
            "return_total": float(end.return_total), "ended_by": end.ended_by, "status": "complete",
            "file": f"episodes/{episode_file_name(record_id)}", "bytes": n_bytes}
