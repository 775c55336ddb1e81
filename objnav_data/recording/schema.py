"""The recording schema: the protobuf messages of an episode file that Foxglove's schemas do not
cover, the summary and reward-breakdown fields, the index table, and the channel schemas.

Built from a descriptor at import (no protoc step); MCAP files carry the schema, so Foxglove,
Rerun (`protobuf` decoder) and `mcap` readers decode these fields by reflection.

Topics and schemas of one episode file (see data/README.md for units):
    /objnav/episode        objnav.EpisodeStart      once, first
    /objnav/step           objnav.Step              per step (t = 0..T, the last one without action)
    /camera/rgb            foxglove.RawImage | foxglove.CompressedImage   per step
    /camera/depth          foxglove.RawImage (32FC1)                      per step, when recorded
    /agent/pose            foxglove.PoseInFrame     per step (world frame; camera yaw, then horizon)
    /map/floor             foxglove.Grid            once (reachable cells, uint8)
    /map/floor_image       foxglove.RawImage mono8  once (the same, as an image for Rerun)
    /map/visits            foxglove.Grid            every `visits_every` steps and at the end (uint16)
    /map/visits_image      foxglove.RawImage mono16 the same, as an image
    /map/targets           foxglove.PosesInFrame    once (target objects of the goal type)
    /objnav/summary        objnav.EpisodeSummary    once, last (absent in a truncated file)
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap_protobuf.schema import build_file_descriptor_set

from objnav_data.dataset.task import DIFFICULTIES

_F = descriptor_pb2.FieldDescriptorProto
_TYPES = {"double": _F.TYPE_DOUBLE, "float": _F.TYPE_FLOAT, "int32": _F.TYPE_INT32, "int64": _F.TYPE_INT64,
          "uint32": _F.TYPE_UINT32, "bool": _F.TYPE_BOOL, "string": _F.TYPE_STRING}

_MESSAGES = {
    "Vec3": [("x", "double"), ("y", "double"), ("z", "double")],
    "TargetObject": [("object_id", "string"), ("object_type", "string"), ("position", ".objnav.Vec3")],
    "EpisodeStart": [
        ("record_id", "string"), ("episode_id", "string"), ("scene", "string"), ("target", "string"),
        ("split", "string"), ("start_position", ".objnav.Vec3"), ("start_yaw", "double"),
        ("start_horizon", "double"), ("shortest_path", "*.objnav.Vec3"), ("shortest_path_length", "double"),
        ("has_shortest_path", "bool"), ("difficulty", "string"), ("backend", "string"), ("noise_seed", "int64"),
        ("policy", "string"), ("width", "uint32"), ("height", "uint32"), ("action_names", "*string"),
        ("reward_scheme", "string"), ("image_codec", "string"), ("grid_origin_x", "double"),
        ("grid_origin_z", "double"), ("cell_size", "double"), ("grid_rows", "uint32"), ("grid_cols", "uint32"),
        ("reachable_cells", "*int32"), ("n_grid", "uint32"), ("targets", "*.objnav.TargetObject"),
        ("env_config_json", "string"), ("depth", "bool"), ("seed", "int64"),
    ],
    "Step": [
        ("step", "uint32"), ("action", "int32"), ("action_name", "string"), ("last_action_success", "bool"),
        ("target_visible", "bool"), ("target_seen", "bool"), ("cell", "int32"), ("cell_visits", "int32"),
        ("cells_visited", "int32"), ("reward", "double"), ("r_slack", "double"), ("r_success", "double"),
        ("r_geodesic", "double"), ("r_explore", "double"), ("r_goal_seen", "double"), ("r_intrinsic", "double"),
        ("count_bonus", "double"), ("delta_bonus", "double"), ("rnd_error", "double"), ("ngu_alpha", "double"),
        ("intrinsic_gate", "double"), ("x", "double"), ("y", "double"), ("z", "double"), ("yaw", "double"),
        ("horizon", "double"), ("path_length", "double"), ("geodesic_distance", "double"),
        ("has_policy", "bool"), ("log_prob", "double"), ("action_probs", "*float"), ("values", "*float"),
        ("done", "bool"),
    ],
    "EpisodeSummary": [
        ("success", "bool"), ("spl", "double"), ("path_length", "double"), ("steps", "uint32"),
        ("return_total", "double"), ("return_intrinsic", "double"), ("ended_by", "string"),
        ("shortest_path_length", "double"), ("cells_visited", "uint32"), ("target_seen", "bool"),
        ("dropped_steps", "uint32"),  # step records a repair could not salvage (damaged chunks); 0 when whole
    ],
}


def _build():
    fd = descriptor_pb2.FileDescriptorProto(name="objnav/recording.proto", package="objnav", syntax="proto3")
    for name, fields in _MESSAGES.items():
        m = fd.message_type.add(name=name)
        for number, (field, kind) in enumerate(fields, 1):
            repeated = kind.startswith("*")
            kind = kind.lstrip("*")
            f = m.field.add(name=field, number=number,
                            label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL)
            if kind.startswith("."):
                f.type, f.type_name = _F.TYPE_MESSAGE, kind
            else:
                f.type = _TYPES[kind]
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fd)
    return {name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"objnav.{name}")) for name in _MESSAGES}


_CLASSES = _build()
Vec3 = _CLASSES["Vec3"]
TargetObject = _CLASSES["TargetObject"]
EpisodeStart = _CLASSES["EpisodeStart"]
Step = _CLASSES["Step"]
EpisodeSummary = _CLASSES["EpisodeSummary"]

STEP_SCALARS = tuple(f for f, kind in _MESSAGES["Step"] if not kind.startswith("*"))

# the reward breakdown's keys (objnav_data.env.rewards.BREAKDOWN_KEYS) as Step fields
BREAKDOWN_FIELDS = {"slack": "r_slack", "success": "r_success", "geodesic": "r_geodesic", "explore": "r_explore",
                    "goal_seen": "r_goal_seen", "intrinsic": "r_intrinsic"}


def summary_message(*, success: bool, spl: float, path_length: float, steps: int, return_total: float,
                    return_intrinsic: float, ended_by: str, shortest_path_length: float | None,
                    cells_visited: int, target_seen: bool, dropped_steps: int = 0):
    """The `/objnav/summary` message: how an episode ended (or was cut, `ended_by="truncated"`)."""
    return EpisodeSummary(success=bool(success), spl=float(spl), path_length=float(path_length), steps=int(steps),
                          return_total=float(return_total), return_intrinsic=float(return_intrinsic),
                          ended_by=ended_by, shortest_path_length=float(shortest_path_length or 0.0),
                          cells_visited=int(cells_visited), target_seen=bool(target_seen),
                          dropped_steps=int(dropped_steps))


# ----- the index: one row per episode file (index.parquet) -----
# an ordered dictionary: sorts easy < medium < hard in pyarrow and polars, not alphabetically
DIFFICULTY_TYPE = pa.dictionary(pa.int8(), pa.string(), ordered=True)
ID_COLUMNS = ("recording_id", "episode_uid")  # the recording's id; recording_id/record_id, unique across recordings
INDEX_SCHEMA = pa.schema([
    ("recording_id", pa.string()), ("episode_uid", pa.string()),
    ("record_id", pa.string()), ("episode_id", pa.string()), ("scene", pa.string()), ("target", pa.string()),
    ("split", pa.string()), ("difficulty", DIFFICULTY_TYPE), ("policy", pa.string()), ("backend", pa.string()),
    ("steps", pa.int64()), ("success", pa.bool_()), ("spl", pa.float64()), ("path_length", pa.float64()),
    ("shortest_path_length", pa.float64()), ("return_total", pa.float64()), ("ended_by", pa.string()),
    ("status", pa.string()), ("file", pa.string()), ("bytes", pa.int64()),
])
INDEX_COLUMNS = tuple(INDEX_SCHEMA.names)
ROW_COLUMNS = tuple(c for c in INDEX_COLUMNS if c not in ID_COLUMNS)  # what a row builder supplies


def difficulty_array(values: list) -> pa.DictionaryArray:
    """Difficulties as the ordered dictionary (easy, medium, hard); anything else is null."""
    codes = [DIFFICULTIES.index(v) if v in DIFFICULTIES else None for v in values]
    return pa.DictionaryArray.from_arrays(pa.array(codes, pa.int8()), pa.array(DIFFICULTIES), ordered=True)


def recording_id_of(directory: Path) -> str:
    """The recording's id from its recording.json (written when it was made); a recording made before
    ids gets one derived from its location, stable from run to run."""
    import json
    import uuid

    path = Path(directory) / "recording.json"
    try:
        found = json.loads(path.read_text()).get("recording_id")
    except (OSError, ValueError, AttributeError):
        found = None
    return found or uuid.uuid5(uuid.NAMESPACE_URL, f"objnav:{Path(directory).resolve()}").hex


def _absent(value):
    """NULL for what a row does not know (NaN: no summary)."""
    return None if isinstance(value, float) and value != value else value


def index_table(rows: list[dict], recording_id: str) -> pa.Table:
    """Index rows (dicts with exactly ROW_COLUMNS, whoever built them; ID_COLUMNS are recomputed) as a
    table sorted by record id, with the recording's id and a globally unique episode id."""
    clean = []
    for row in rows:
        row = {k: v for k, v in row.items() if k not in ID_COLUMNS}
        if row.keys() != set(ROW_COLUMNS):
            raise ValueError(f"index row of {row.get('record_id')!r} has columns {sorted(row)}, not {ROW_COLUMNS}")
        row = {k: _absent(v) for k, v in row.items()}
        if row["status"] != "complete":
            row["spl"] = None  # an episode without its end has no SPL
        clean.append(row)
    clean.sort(key=lambda r: r["record_id"])
    columns = {"recording_id": pa.array([recording_id] * len(clean), pa.string()),
               "episode_uid": pa.array([f"{recording_id}/{r['record_id']}" for r in clean], pa.string())}
    for name in ROW_COLUMNS:
        values = [r[name] for r in clean]
        columns[name] = difficulty_array(values) if name == "difficulty" else \
            pa.array(values, INDEX_SCHEMA.field(name).type)
    return pa.table(columns, schema=INDEX_SCHEMA)


class IndexFile:
    """A recording's `index.parquet`, rewritten as its episodes finish. Each row is turned into
    Arrow once, when it is added, and the rows added are not kept as Python, so a rewrite costs
    Arrow's concatenation, sort and encoding (Python over every row so far made the periodic index
    of a long recording quadratic in its episodes, and its rows ~1.5 kB each for its whole life)."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self._table: pa.Table | None = None  # the rows added so far, sorted by record id

    @property
    def path(self) -> Path:
        return self.directory / "index.parquet"

    @property
    def num_rows(self) -> int:
        return 0 if self._table is None else self._table.num_rows

    @property
    def bytes(self) -> int:
        """Bytes of the episode files of the rows added (a row without them counts 0)."""
        return 0 if self._table is None else int(pc.sum(self._table.column("bytes")).as_py() or 0)

    def add(self, rows: list[dict]) -> None:
        """Rows of episodes not added before (index_table's columns)."""
        if rows:
            new = index_table(rows, recording_id_of(self.directory))
            self._table = new if self._table is None else pa.concat_tables([self._table, new]).sort_by("record_id")

    def write(self) -> Path:
        """`index.parquet` of the rows added, replaced atomically."""
        table = self._table if self._table is not None else index_table([], recording_id_of(self.directory))
        path = self.path
        tmp = path.with_name(".index.parquet.tmp")
        tmp.write_bytes(parquet_bytes(table))
        os.replace(tmp, path)
        return path


def parquet_bytes(table: pa.Table) -> pa.Buffer:
    """`table` as a Parquet file's bytes, made in memory: then written in one call, ~0.2-0.4 ms less
    than through Arrow's file sink for an index of 15-200 rows (a /tmp script, 2026-12-24)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue()


def write_index(directory: Path, rows: list[dict]) -> Path:
    """`index.parquet` in the recording directory, replaced atomically."""
    index = IndexFile(directory)
    index.add(rows)
    return index.write()


# ----- schemas an episode file's channels use -----
@functools.lru_cache(maxsize=None)
def schema_data(message_class) -> bytes:
    """The serialized FileDescriptorSet MCAP stores as a protobuf channel's schema."""
    return build_file_descriptor_set(message_class).SerializeToString()


SCHEMA_CLASSES = {cls.DESCRIPTOR.full_name: cls for cls in (
    EpisodeStart, Step, EpisodeSummary, RawImage, CompressedImage, Grid, PoseInFrame, PosesInFrame)}
