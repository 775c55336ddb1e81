"""Write rollouts to a recording: one MCAP file per episode, an index, and recording.json.

The writer takes what any rollout loop has: the observation and the typed records an
`ObjectNavEnv` hands on (`objnav_data.env.records`: `EpisodeStart` at reset, a `StepRecord` per
observation, `EpisodeEnd` at the end), also through a vector env, so the same code records
scripted policies and training workers. Building the episode header (grid, reachable cells, the
env config) is the writer's job, not the env's.
Step t of a file holds the observation the policy saw (frame, pose, flags) and, when an action
followed, the action, the policy's outputs and the reward it earned; the last step (t = T)
is the final observation, with action -1.

Crash safety: a file is written as `episodes/.NAME.mcap.part` and renamed to `NAME.mcap` when
the episode ends. Every `flush_every` steps the writer closes the current chunk (the first holds
the episode's header too) and flushes it to the OS, so a killed process (even SIGKILL) loses at
most the last `flush_every` steps of the episode in flight; the reader recovers the rest.
"""

from __future__ import annotations

import functools
import io
import json
import math
import os
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp

from objnav_data.env.config import config_dict
from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord
from objnav_data.errors import ObjnavError
from objnav_data.recording import schema as rs
from objnav_data.recording.lock import WriterLock
from objnav_data.recording.mcap_write import McapWriter
from objnav_data.recording.reader import index_row as file_index_row
from objnav_data.recording.repair import repair_file
from objnav_data.recording.schema import BREAKDOWN_FIELDS, IndexFile, recording_id_of, schema_data
from objnav_data.recording.writer_process import WriterProcess
from objnav_data.recording.writer_thread import BackgroundEpisode, WriterThread, owned

IMAGE_CODECS = ("raw", "png", "jpeg")
WRITERS = ("thread", "process", "inline")
COMPRESSIONS = {"none": "", "zstd": "zstd", "lz4": "lz4"}


@dataclass(frozen=True)
class RecorderOptions:
    image_codec: str = "raw"  # raw | png | jpeg
    jpeg_quality: int = 90
    compression: str = "zstd"  # MCAP chunk compression: zstd (the default, by measurement: data/README.md) | lz4 | none
    flush_every: int = 4  # steps per chunk: the most a kill can lose of the episode in flight
    visits_every: int = 10  # visit-count grid every this many steps (and at the end)
    # where files are made: thread (an episode's whole file work on the recording's writer thread:
    # writer_thread.py; the default, by measurement: data/README.md), process (in a child process:
    # writer_process.py; cheaper for small frames) or inline (in the stepping thread)
    writer: str = "thread"

    def __post_init__(self) -> None:
        if self.image_codec not in IMAGE_CODECS:
            raise ObjnavError(f"image codec must be one of {', '.join(IMAGE_CODECS)}, got {self.image_codec!r}")
        if self.compression not in COMPRESSIONS:
            raise ObjnavError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {self.compression!r}")
        if self.writer not in WRITERS:
            raise ObjnavError(f"writer must be one of {', '.join(WRITERS)}, got {self.writer!r}")
        if self.flush_every < 1 or self.visits_every < 1:
            raise ObjnavError("flush_every and visits_every must be at least 1")


def _quat_yaw_pitch(yaw_deg: float, pitch_deg: float = 0.0) -> tuple[float, float, float, float]:
    """(x, y, z, w): yaw about +y (AI2-THOR's), then pitch about the camera's +x (down positive)."""
    cy, sy = math.cos(math.radians(yaw_deg) / 2), math.sin(math.radians(yaw_deg) / 2)
    cp, sp = math.cos(math.radians(pitch_deg) / 2), math.sin(math.radians(pitch_deg) / 2)
    return (cy * sp, sy * cp, -sy * sp, cy * cp)


def stamp(t_ns: int) -> bytes:
    """A foxglove message's `timestamp` (field 1 of each stamped schema) serialized alone: a step's
    messages append the same bytes to the rest of each (protobuf merges concatenated fields), so
    the time is encoded once a step instead of once a message."""
    seconds, nanos = divmod(t_ns, 1_000_000_000)
    return RawImage(timestamp=Timestamp(seconds=seconds, nanos=nanos)).SerializeToString()


def _pose(x: float, y: float, z: float, q, stamp_bytes: bytes) -> bytes:
    msg = PoseInFrame(frame_id="world")
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = q
    return msg.SerializeToString() + stamp_bytes


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


_RAW_DATA_TAG = _varint((RawImage.DESCRIPTOR.fields_by_name["data"].number << 3) | 2)
# every stamped foxglove schema the writer uses has `timestamp` as field 1 (a test checks), so one
# serialized stamp fits them all
STAMPED = (RawImage, CompressedImage, PoseInFrame, PosesInFrame, Grid)


@functools.lru_cache(maxsize=32)
def _raw_head(width: int, height: int, encoding: str, step: int, frame_id: str, nbytes: int) -> tuple[bytes, bytes]:
    """A RawImage's fields but the timestamp and the pixels, and the pixels' tag and length."""
    head = RawImage(width=width, height=height, encoding=encoding, step=step, frame_id=frame_id)
    return head.SerializeToString(), _RAW_DATA_TAG + _varint(nbytes)


def encode_raw_image(frame: np.ndarray, encoding: str, t_ns: int, frame_id: str = "camera",
                     stamp_bytes: bytes | None = None) -> tuple:
    """A serialized foxglove.RawImage as its parts: the fields, then the pixels as they are (not
    copied here; protobuf would copy them twice), for `McapWriter.add_message`."""
    frame = np.ascontiguousarray(frame)
    step = frame.shape[1] * (frame.itemsize * (frame.shape[2] if frame.ndim == 3 else 1))
    head, data_head = _raw_head(frame.shape[1], frame.shape[0], encoding, step, frame_id, frame.nbytes)
    return head + (stamp(t_ns) if stamp_bytes is None else stamp_bytes) + data_head, memoryview(frame).cast("B")


def encode_image(frame: np.ndarray, codec: str, quality: int = 90, t_ns: int = 0, stamp_bytes: bytes | None = None):
    """A frame as a serialized foxglove.RawImage (rgb8, in parts) or a foxglove.CompressedImage (png, jpeg)."""
    if codec == "raw":
        return encode_raw_image(frame, "rgb8", t_ns, stamp_bytes=stamp_bytes)
    else:
        from PIL import Image

        buf = io.BytesIO()
        if codec == "png":
            Image.fromarray(frame).save(buf, format="PNG", compress_level=1)
        else:
            Image.fromarray(frame).save(buf, format="JPEG", quality=quality)
        msg = CompressedImage(format=codec, data=buf.getvalue(), frame_id="camera")
    msg.timestamp.FromNanoseconds(t_ns)
    return msg.SerializeToString()


def _grid_messages(start: EpisodeStart, values: np.ndarray, kind: str) -> tuple[Grid, RawImage]:
    """An (rows, cols) array as foxglove.Grid on the floor plane and as a RawImage, without timestamps
    (`_tail` appends them)."""
    rows, cols = values.shape
    cell = start.grid.cell
    grid = Grid(frame_id="world", column_count=cols, data=np.ascontiguousarray(values).tobytes())
    grid.cell_size.x = grid.cell_size.y = cell
    grid.cell_stride = values.itemsize
    grid.row_stride = cols * values.itemsize
    grid.fields.append(PackedElementField(name=kind, offset=0, type=PackedElementField.UINT8 if values.itemsize == 1
                                          else PackedElementField.UINT16))
    ox, oz = start.grid.origin
    grid.pose.position.x, grid.pose.position.y, grid.pose.position.z = ox - cell / 2, 0.0, oz - cell / 2
    h = math.sqrt(0.5)  # +90 deg about x: the grid's rows run along world +z
    grid.pose.orientation.x, grid.pose.orientation.w = h, h
    image = RawImage(width=cols, height=rows, encoding="mono8" if values.itemsize == 1 else "mono16",
                     step=cols * values.itemsize, data=grid.data, frame_id="map")
    return grid, image


def _tail(message_class, stamp_bytes: bytes, data: bytes) -> bytes:
    """A message's timestamp and data serialized alone, to append to the shared rest of it."""
    return stamp_bytes + message_class(data=data).SerializeToString()


@dataclass(frozen=True)
class SceneParts:
    """What every episode of one scene and config writes alike, serialized: the EpisodeStart fields
    of the grid and the config, the floor Grid and RawImage without timestamps, and the visit-count
    Grid and RawImage without data and timestamps; and the reachable cells' indices. An episode
    appends its own fields to these bytes (protobuf parses concatenated messages as one, merged): a
    header's messages take 10 us instead of 158, a visit map's 12 instead of 24 (a /tmp script)."""

    episode_start: bytes
    floor: bytes
    floor_image: bytes
    visits: bytes
    visits_image: bytes
    cells: np.ndarray  # the reachable cells' flat indices in the grid, read-only


@functools.lru_cache(maxsize=16)
def _cached_config_json(cfg) -> str:
    return json.dumps(config_dict(cfg))


def _config_json(cfg) -> str:
    """The env config as every episode header carries it: made once per config (70 us a header)."""
    try:
        return _cached_config_json(cfg)
    except TypeError:  # a config holding a list (built in code, not loaded): not hashable
        return json.dumps(config_dict(cfg))


def topics(codec: str, depth: bool) -> tuple[tuple[str, type], ...]:
    """(topic, message class) of every channel an episode file has, in the order registered."""
    image = RawImage if codec == "raw" else CompressedImage
    return (("/objnav/episode", rs.EpisodeStart), ("/map/floor", Grid), ("/map/floor_image", RawImage),
            ("/map/targets", PosesInFrame), ("/camera/rgb", image), *((("/camera/depth", RawImage),) if depth else ()),
            ("/agent/pose", PoseInFrame), ("/objnav/step", rs.Step), ("/map/visits", Grid),
            ("/map/visits_image", RawImage), ("/objnav/summary", rs.EpisodeSummary))


@functools.lru_cache(maxsize=8)
def channel_records(codec: str, depth: bool) -> tuple[tuple[bytes, ...], tuple[bytes, ...], dict[str, int]]:
    """The schema records (one per message type) and channel records every episode file registers
    first, and each topic's channel id: made once, not once per file (~70 us an episode)."""
    w = McapWriter(None)
    schema_ids: dict[str, int] = {}
    ids = {}
    for topic, cls in topics(codec, depth):
        name = cls.DESCRIPTOR.full_name
        if name not in schema_ids:
            schema_ids[name] = w.register_schema(name, "protobuf", schema_data(cls))
        ids[topic] = w.register_channel(topic, "protobuf", schema_ids[name])
    return (*w.registered(), ids)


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
            env_config_json=_config_json(cfg), depth=bool(cfg.depth))
        floor = np.zeros(g.shape, np.uint8)
        floor.flat[cells] = 255
        grid, image = _grid_messages(s, floor, "reachable")
        visits, visits_image = _grid_messages(s, np.zeros(g.shape, np.uint16), "visits")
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
        self._put("/map/visits", self._shared.visits + _tail(Grid, st, counts), t_ns)
        self._put("/map/visits_image", self._shared.visits_image + _tail(RawImage, st, counts), t_ns)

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
        self._put("/agent/pose", _pose(x, y, z, _quat_yaw_pitch(yaw, horizon), st), t_ns)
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


class ProcessEpisode:
    """An `EpisodeWriter` made and driven in a `WriterProcess`, with the same methods."""

    def __init__(self, process: WriterProcess, record_id: str, start: EpisodeStart, obs: dict, first: StepRecord,
                 policy: str, seed: int) -> None:
        self.record_id, self._process, self._start, self._policy = record_id, process, start, policy
        self._end = self._last = self._bytes = None
        process.begin(record_id, start, obs, first, policy, seed)

    def step(self, action: int, obs: dict, record: StepRecord, end: EpisodeEnd | None = None,
             policy_out: dict | None = None) -> bool:
        self._process.step(self.record_id, int(action), obs, record, end, policy_out)  # it copies them
        if end is None:  # (`ended`, written out: a call less a step)
            return False
        self._end, self._last = end, record
        return True

    def ended(self, record: StepRecord, end: EpisodeEnd | None) -> bool:
        """Note a step handed over by other means (`RecordingWriter.step_all`); True at the end."""
        if end is not None:
            self._end, self._last = end, record
        return end is not None

    def index_row(self) -> dict:
        return index_row(self.record_id, self._start, self._policy, self._end, self._last)

    @property
    def bytes(self) -> int | None:
        if self._bytes is None:  # taken out of the process's reports once known: they would grow a run long
            self._bytes = self._process.written.pop(self.record_id, None)
        return self._bytes

    def abort(self) -> None:
        try:
            self._process.abort(self.record_id)
            self._process.join()
        except Exception:  # what a crash would leave: the file as far as it got
            pass


def batch_row(batch: dict | None, i: int) -> dict | None:
    """Row i of a dict of arrays with a row per episode (`RecordingWriter.step_all`'s), as one
    episode's observation or policy outputs; None for none."""
    return {k: v[i] for k, v in batch.items()} if batch else None


def _fill_bytes(writing: list) -> None:
    for episode, row in writing:
        row["bytes"] = episode.bytes


def _check_records(start, first) -> None:
    if not isinstance(start, EpisodeStart) or not isinstance(first, StepRecord):
        raise ObjnavError("recording needs an ObjectNavEnv's reset records (info['episode_start'] and "
                          "info['record'])")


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


class RecordingWriter:
    """A recording directory: `begin()` an episode per reset, the index on `close()`."""

    def __init__(self, directory: str | Path, options: RecorderOptions = RecorderOptions(),
                 meta: dict | None = None, prefix: str = "", index_every: int = 100, lock: bool | None = None,
                 lock_fd: int | None = None) -> None:
        """`meta` makes this the recording's owner: it writes recording.json and, unless `lock=False`,
        holds the writer lock until `close()` (worker processes writing episode files pass neither).
        `lock_fd`: the writer lock as its owner in this process holds it (`lock_fileno()`), for a
        writer process of this writer's to hold as well, so the lock lasts while the child writes."""
        self.directory = Path(directory)
        self.episodes_dir = self.directory / "episodes"
        try:
            self.episodes_dir.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise ObjnavError(f"{self.directory}: exists and is not a recording directory; choose another "
                              "output directory") from None
        except OSError as exc:
            raise ObjnavError(f"{self.directory}: cannot be created ({exc.strerror})") from None
        self._lock = WriterLock(self.directory, "a recorder") if (meta is not None if lock is None else lock) else None
        self._lock_fd = self._lock.fileno() if self._lock is not None else lock_fd
        self.options, self.prefix, self.index_every = options, prefix, index_every
        self.episodes = 0  # finished so far
        self._new: list[dict] = []  # finished episodes' rows not yet in the index (it keeps them as Arrow)
        self._index = IndexFile(self.directory)
        self._indexed = 0  # episodes in the last periodic index
        self._writing: list[tuple[EpisodeWriter, dict]] = []  # finished, maybe not written yet
        self._open: dict[str, object] = {}  # record id -> episode begun and not `finished()` yet
        self._thread: WriterThread | None = None  # started by the first episode that wants it
        self._process: WriterProcess | None = None  # likewise
        self._process_bytes: int | None = None  # what its files took, once it has ended
        self._seq = 0
        self._scene_headers: dict = {}  # EpisodeWriter._scene_parts', for this recording's episodes
        if meta is not None:  # the recording keeps its id when its owner comes back (a resumed training run)
            meta = {"recording_id": recording_id_of(self.directory) if (self.directory / "recording.json").exists()
                    else uuid.uuid4().hex, **meta, "recorder": asdict(options)}
            tmp = self.directory / ".recording.json.tmp"
            tmp.write_text(json.dumps(meta, indent=2, default=str))
            os.replace(tmp, self.directory / "recording.json")

    def begin(self, start: EpisodeStart, obs: dict, first: StepRecord, policy: str, seq: int | None = None,
              seed: int = 0) -> EpisodeWriter:
        """A new episode file from an env's reset: its EpisodeStart, observation and StepRecord."""
        seq = self._seq if seq is None else seq
        self._seq = max(self._seq, seq) + 1
        record_id = f"{self.prefix}{seq:06d}_{start.episode.id}"
        _check_records(start, first)
        episode = self._open[record_id] = self._episode(record_id, start, obs, first, policy, seed)
        return episode

    def start(self) -> None:
        """Start the writer thread or process now instead of with the first episode: a process's
        child takes ~0.4 s to be ready (its imports and pyarrow's first use, bench/record_speed.py),
        which then overlaps what the caller does next (making its envs) instead of stalling the
        first episodes."""
        if self.options.writer == "process" and self._process is None:
            self._process = WriterProcess(self.episodes_dir, self.options, self._lock_fd)
        elif self.options.writer == "thread" and self._thread is None:
            self._thread = WriterThread()

    def _episode(self, record_id: str, start: EpisodeStart, obs: dict, first: StepRecord, policy: str, seed: int):
        """The episode's writer of the kind `options.writer` names."""
        if self._process is None and self._thread is None:  # (a call less an episode when started)
            self.start()
        if self._process is not None:
            return ProcessEpisode(self._process, record_id, start, obs, first, policy, seed)
        if self._thread is None:
            return EpisodeWriter(self.episodes_dir, record_id, start, obs, first, policy, self.options, seed,
                                 self._scene_headers)
        make = functools.partial(EpisodeWriter, self.episodes_dir, record_id, start, owned(obs), first, policy,
                                 self.options, seed, self._scene_headers)
        return BackgroundEpisode(self._thread, record_id, make, functools.partial(index_row, record_id, start, policy))

    def step_all(self, episodes: list, actions, obs: dict, records: list, ends: list,
                 policy: dict | None = None) -> None:
        """One step of each of `episodes` (those of a vector env's envs, say): `obs` and `policy`
        hold arrays with a row per episode, which the writer may keep (give it fresh ones each
        call); `records` and `ends` an entry each. With a writer process this is one message."""
        if self._process is not None:  # then every episode is one of its ProcessEpisodes
            self._process.step_all([e.record_id for e in episodes], actions, obs, records, ends, policy)
            for e, record, end in zip(episodes, records, ends):
                e.ended(record, end)
            return
        for i, e in enumerate(episodes):
            e.step(int(actions[i]), batch_row(obs, i), records[i], ends[i], batch_row(policy, i))

    def finished(self, episode: EpisodeWriter) -> dict:
        """The episode's index row; its `bytes` are filled in once the file is written (`drain()`)."""
        row = episode.index_row()
        self._open.pop(row["record_id"], None)
        self.episodes += 1
        self._new.append(row)
        self._writing.append((episode, row))
        # every index_every episodes, then every tenth more: a rewrite costs O(rows), so O(1) an episode
        if self.index_every and self.episodes - self._indexed >= max(self.index_every, self._indexed // 10):
            self._indexed = self.episodes
            if self._process is not None:  # written by the child, after the episodes' files: no waiting for it
                self._index_in_child()
            elif self._thread is None:  # inline
                self.drain()
                self._index_new()
            else:  # on the writer thread, after the episodes' files: the stepping thread does not wait
                writing, self._writing, new, self._new = self._writing, [], self._new, []
                self._thread.submit(lambda: (_fill_bytes(writing), self._index.add(new), self._index.write()))
        return row

    def end_in_flight(self, episodes: list) -> None:
        """End episodes still in progress (a training run's, when it stops) as truncated episodes:
        their steps written, their files made whole (`repair_file`: `ended_by` truncated) and their
        rows in the index, so that a run which ended normally leaves a recording `verify` calls
        whole instead of `.part` files for `repair`. A kill still leaves `.part` files."""
        for episode in episodes:
            episode.abort()  # its steps so far in its .part file (each kind's abort waits for that)
        for episode in episodes:
            part = self.episodes_dir / part_file_name(episode.record_id)
            if part.exists():
                final, _ = repair_file(part)
                self._new.append(file_index_row(final, self.directory))
                self._open.pop(episode.record_id, None)
        self._new += self.whole_unfinished()

    def whole_unfinished(self) -> list[dict]:
        """Index rows of begun episodes whose files are whole though `finished()` took no row (a stop
        between an episode's last step and its row); after `drain()`, when the writer has written
        what it was handed. They count as finished from here."""
        rows = []
        for record_id in list(self._open):
            final = self.episodes_dir / episode_file_name(record_id)
            if final.exists():
                rows.append(file_index_row(final, self.directory))
                del self._open[record_id]
        return rows

    def _index_in_child(self) -> None:
        """The index with the rows not in it yet, written by the writer process's child after the
        files before it; the rows whose sizes it has reported are done with here (the child fills
        in the rest)."""
        _fill_bytes(self._writing)
        self._writing = [(e, row) for e, row in self._writing if row["bytes"] is None]
        new, self._new = self._new, []
        self._process.index(new)

    def _index_new(self) -> Path:
        """The index with every finished episode (after `drain()`: their files written)."""
        new, self._new = self._new, []
        self._index.add(new)
        return self._index.write()

    @property
    def bytes(self) -> int:
        """Bytes of the episode files written so far (with a writer process: as it has reported them)."""
        if self._process is not None:
            return self._process.bytes
        if self._process_bytes is not None:  # its child has ended
            return self._process_bytes
        return self._index.bytes + sum(r["bytes"] or 0 for r in self._new)

    def drain(self, last: bool = False) -> None:
        """Until every finished episode is written (its file renamed, its row's bytes known).
        `last`: nothing more will be handed over, so a writer process ends in the same round trip
        (the episodes in flight left as `.part` files)."""
        if self._thread is not None or self._process is not None:
            try:
                self._process.end() if last and self._process is not None else (self._thread or self._process).join()
            except OSError as exc:
                raise ObjnavError(f"{self.episodes_dir}: an episode file cannot be written ({exc.strerror or exc}); "
                                  "the finished episodes are kept (free space, then objnav-data repair)") from None
        writing, self._writing = self._writing, []
        _fill_bytes(writing)

    def close(self) -> Path:
        """Every episode handed over written, then the index (with a writer process, the child
        writes it as the last of its work)."""
        try:
            child = self._process is not None
            if child:
                self._index_in_child()
            self.drain(last=True)
            return self._index.path if child else self._index_new()
        finally:
            self.shutdown()

    def shutdown(self) -> None:
        """Stop the writer thread (after what it holds is written) and release the lock."""
        if self._thread is not None:
            self._thread.close()
            self._thread = None
        if self._process is not None:
            self._process.close()
            self._process_bytes, self._process = self._process.bytes, None
        self.release()

    def lock_fileno(self) -> int | None:
        """The writer lock's descriptor while this writer holds it (None otherwise)."""
        return self._lock.fileno() if self._lock is not None else None

    def release(self) -> None:
        """Let another writer have the recording (`close()` does this too)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None
