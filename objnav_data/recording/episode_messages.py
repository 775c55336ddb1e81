"""An episode file's messages as bytes: frames, poses and floor grids as foxglove's protobuf
schemas, the timestamps, what every episode of a scene shares (`SceneParts`), and the schema and
channel records every file registers first. Serialized in parts where that saves a copy or a
second serialization (a step's stamp once for all its messages, a frame's pixels as they are)."""

from __future__ import annotations

import functools
import io
import json
import math
from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp

from objnav_data.env.config import EnvConfig, config_dict
from objnav_data.env.records import EpisodeStart
from objnav_data.recording import schema as rs
from objnav_data.recording.mcap_write import McapWriter
from objnav_data.recording.schema import schema_data


def quat_yaw_pitch(yaw_deg: float, pitch_deg: float = 0.0) -> tuple[float, float, float, float]:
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


def pose_bytes(x: float, y: float, z: float, q: tuple[float, float, float, float], stamp_bytes: bytes) -> bytes:
    """A serialized foxglove.PoseInFrame in the world frame: position, quaternion (x, y, z, w), stamp."""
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


def grid_messages(start: EpisodeStart, values: np.ndarray, kind: str) -> tuple[Grid, RawImage]:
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


def stamped_tail(message_class: type, stamp_bytes: bytes, data: bytes) -> bytes:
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


def config_json(cfg: EnvConfig) -> str:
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
