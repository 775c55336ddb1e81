"""Read recordings: `Recording(DIR).index`, `.episodes(...)`, `.episode(id)`.

Episode files are scanned in write order (`mcap_scan`, zero-copy, every chunk CRC-checked),
which also yields every message of the complete chunks of a truncated file (a `.part` left by a
killed recorder); the torn tail is dropped. A damaged file (a CRC or structure that does not check
out, or a finished `.mcap` cut short) raises `RecordingError` with one line naming the record and
byte offset; `Recording` skips such files and lists them in `problems`, so one bad file never
stops the rest. The index comes from the `mcap` library's seeking reader (summary section, its
CRC and the CRCs of the chunks it reads checked). A file that is not an objnav episode raises
`RecordingError` with one line.
"""

from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import make_reader

from objnav_data.env.visit_grid import visit_counts_per_step
from objnav_data.recording import schema as rs
from objnav_data.errors import ObjnavError
from objnav_data.recording.mcap_scan import NotMcap, raw_image_fields, scan, summary_crc_ok
from objnav_data.recording.schema import BREAKDOWN_FIELDS, INDEX_SCHEMA, index_table, recording_id_of

STEP_FIELDS = rs.STEP_SCALARS


class RecordingError(ObjnavError):
    """A file or directory that is not a readable objnav recording."""


def _message_dict(msg) -> dict:
    """A protobuf message as plain Python values, every field present (faster than json_format)."""
    out = {}
    for f in msg.DESCRIPTOR.fields:
        value = getattr(msg, f.name)
        if f.message_type is not None:
            out[f.name] = [_message_dict(v) for v in value] if _repeated(f) else _message_dict(value)
        else:
            out[f.name] = list(value) if _repeated(f) else value
    return out


def _repeated(f) -> bool:
    return getattr(f, "is_repeated", None) if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED


@dataclass
class RecordedEpisode:
    """One episode, decoded. Arrays over steps t = 0..T (T = number of actions)."""

    record_id: str
    path: Path
    metadata: dict
    summary: dict | None
    steps: dict[str, np.ndarray]  # every Step scalar, length T + 1
    frames: np.ndarray | None  # (T + 1, H, W, 3) uint8
    depth: np.ndarray | None  # (T + 1, H, W) float32
    action_probs: np.ndarray | None  # (T, n_actions)
    values: np.ndarray | None  # (T, n_heads)
    visits: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (step, (rows, cols) counts image)
    integrity: str = "complete"  # of the file: complete | cut (ends early) | damaged (read with salvage=True)
    problems: list[str] = field(default_factory=list)  # one line per damaged or cut record

    @property
    def gaps(self) -> list[tuple[int, int]]:
        """(last step before, first step after) of every run of steps lost to damage."""
        s = self.steps["step"]
        jumps = np.flatnonzero(np.diff(s) != 1) if len(s) > 1 else np.zeros(0, np.int64)
        return [(int(s[k]), int(s[k + 1])) for k in jumps]

    def contiguous_steps(self) -> int:
        """Steps from t = 0 on with none lost (all of them unless a repair dropped damaged chunks)."""
        s = self.steps["step"]
        if not len(s) or s[0] != 0:
            return 0
        jumps = np.flatnonzero(np.diff(s) != 1)
        return int(jumps[0] + 1) if len(jumps) else len(s)

    @property
    def truncated(self) -> bool:
        return self.summary is None or self.summary.get("ended_by") == "truncated"

    @property
    def n_actions_taken(self) -> int:
        return int(np.count_nonzero(self.steps["action"] >= 0))

    def _acted(self, name: str) -> np.ndarray:
        return self.steps[name][self.steps["action"] >= 0]

    @property
    def actions(self) -> np.ndarray:
        return self._acted("action")

    @property
    def rewards(self) -> np.ndarray:
        return self._acted("reward")

    @property
    def breakdown(self) -> dict[str, np.ndarray]:
        return {k: self._acted(name) for k, name in BREAKDOWN_FIELDS.items()}

    @property
    def log_probs(self) -> np.ndarray | None:
        return self._acted("log_prob") if self.steps["has_policy"].any() else None

    @property
    def poses(self) -> np.ndarray:
        """(T + 1, 5): x, y, z, yaw (deg), camera horizon (deg)."""
        return np.stack([self.steps[k] for k in ("x", "y", "z", "yaw", "horizon")], axis=1)

    def counts_per_step(self) -> np.ndarray:
        """(T + 1, n_grid) uint16: the env's visit counts of every reachable cell after each step's
        observation, from the recorded (cell, cell_visits) pairs (no counting again)."""
        return visit_counts_per_step(self.steps["cell"], self.steps["cell_visits"], int(self.metadata["n_grid"]))

    @property
    def final_counts(self) -> np.ndarray | None:
        return self.visits[-1][1] if self.visits else None


def _decode_image(schema_name: str, data) -> np.ndarray:
    """A frame or grid image from a foxglove.RawImage (zero-copy view) or CompressedImage."""
    if schema_name == "foxglove.RawImage":
        width, height, encoding, pixels = raw_image_fields(data)
        dtype, channels = _ENCODINGS.get(encoding, (None, 0))
        if dtype is None:
            raise RecordingError(f"unsupported image encoding {encoding!r}")
        shape = (height, width, channels) if channels > 1 else (height, width)
        return np.frombuffer(pixels, dtype).reshape(shape)
    m = CompressedImage.FromString(bytes(data))
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(m.data)).convert("RGB"))


_ENCODINGS = {"rgb8": (np.uint8, 3), "32FC1": (np.dtype("<f4"), 1), "mono16": (np.dtype("<u2"), 1),
              "mono8": (np.uint8, 1)}


def read_episode(path: str | Path, frames: bool = True, salvage: bool = False,
                 check_crc: bool = True) -> RecordedEpisode:
    """Decode one episode file; `frames=False` skips the images.

    A truncated `.part` reads as its whole steps. A damaged file, or a finished `.mcap` cut short,
    raises `RecordingError` naming the first bad record and its byte offset, unless `salvage`: then
    the intact chunks are returned, with `integrity` and `problems` saying what was lost.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    try:
        with scan(path, check_crc=check_crc) as s:
            ep = _decode(path, s, frames)
    except NotMcap as exc:
        if path.suffix == ".rrd":
            raise RecordingError(f"{path}: a Rerun recording, not an episode file; open it with "
                                 f"`rerun {path}`") from None
        raise RecordingError(f"{path}: not an MCAP file ({exc}); check the path or run `objnav-data verify` "
                             "on the recording") from None
    except DecodeError as exc:
        raise RecordingError(f"{path}: a message does not decode ({exc}); the file is corrupt") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    bad = ep.integrity == "damaged" or (ep.integrity == "cut" and not path.name.endswith(".part"))
    if bad and not salvage:
        what = "damaged" if ep.integrity == "damaged" else "cut short (a finished file)"
        raise RecordingError(f"{path}: {what}: {ep.problems[0]}; run `objnav-data repair` on the recording "
                             "to salvage its intact chunks")
    return ep


def _decode(path: Path, messages, frames: bool) -> RecordedEpisode:
    start = summary = None
    steps, images, depths, visits, times = [], [], [], [], []
    first = True
    for topic, schema, data, log_time in messages:
        if first:
            if (topic != "/objnav/episode" or schema != "objnav.EpisodeStart") and not messages.problems:
                for _ in messages:  # damage further on explains it better than "foreign"
                    pass
                if messages.state == "damaged":
                    raise RecordingError(f"{path}: damaged: {messages.problems[0].line()}; run `objnav-data repair`"
                                         " on the recording to salvage its intact chunks")
                raise RecordingError(f"{path}: not an objnav episode recording (first channel {topic!r}, "
                                     f"schema {schema!r}); record with objnav-record")
            first = False
        if topic == "/objnav/step":
            steps.append(rs.Step.FromString(data))
            times.append(log_time)
        elif topic == "/camera/rgb":
            images.append((schema, data) if frames else None)
        elif topic == "/camera/depth" and frames:
            depths.append(data)
        elif topic == "/map/visits_image":  # counts after this many step records
            visits.append((len(steps), _decode_image(schema, data).copy()))
        elif topic == "/objnav/episode":
            start = rs.EpisodeStart.FromString(data)
        elif topic == "/objnav/summary":
            summary = _message_dict(rs.EpisodeSummary.FromString(data))
    problems = [p.line() for p in messages.problems]
    if start is None:
        lost = f" ({problems[0]})" if problems else ""
        raise RecordingError(f"{path}: no objnav episode header in the readable part of the file{lost}")
    if not start.record_id or not start.episode_id:
        raise RecordingError(f"{path}: its /objnav/episode header has no record or episode id; not an objnav "
                             "episode (record with objnav-record)")
    # whole steps only: a step's frame is written before its step record
    n = min(len(steps), len(images))
    steps = steps[:n]
    frame_array = depth_array = None
    if frames and n:  # one copy each, out of the mapped file, before the views are dropped
        frame_array = _stack([_decode_image(*images[k]) for k in range(n)])
        if depths:
            depth_array = _stack([_decode_image("foxglove.RawImage", d) for d in depths[:n]])
    images.clear()
    depths.clear()
    meta = _header_meta(path, start)
    table = {name: np.array([getattr(s, name) for s in steps]) for name in STEP_FIELDS}
    table["log_time_ns"] = np.array(times[:n], dtype=np.int64)  # wall clock when the step was recorded
    if n == 0:
        table["action"] = np.zeros(0, np.int64)
    acted = [s for s in steps if s.action >= 0]
    probs = np.array([list(s.action_probs) for s in acted], np.float32) if acted and acted[0].action_probs else None
    values = np.array([list(s.values) for s in acted], np.float32) if acted and acted[0].values else None
    return RecordedEpisode(
        record_id=meta.get("record_id") or path.name.split(".mcap")[0].lstrip("."), path=path, metadata=meta,
        summary=summary, steps=table, frames=frame_array, depth=depth_array, action_probs=probs, values=values,
        visits=[(k, v) for k, v in visits if k <= n], integrity=messages.state, problems=problems,
    )


def _header_meta(path: Path, start) -> dict:
    meta = _message_dict(start)
    try:
        meta["env_config"] = json.loads(meta.pop("env_config_json") or "{}")
    except ValueError:
        raise RecordingError(f"{path}: the episode header's env_config_json does not parse; the file is "
                             "damaged (run `objnav-data verify`)") from None
    return meta


def _stack(views: list[np.ndarray]) -> np.ndarray:
    out = np.empty((len(views),) + views[0].shape, views[0].dtype)
    for k, v in enumerate(views):
        out[k] = v
    views.clear()
    return out


def read_header(path: Path, check: bool = True) -> tuple[dict, dict | None, int]:
    """(episode start, summary or None, whole steps) of a file.

    `check` reads the whole file, every CRC checked (a damaged file raises `RecordingError`); without
    it, as little as it can: the summary section (its CRC checked) and the chunks holding the header
    and summary (theirs checked), falling back to the whole file when there is no intact summary.
    """
    if check:
        ep = read_episode(path, frames=False)
        return ep.metadata, ep.summary, len(ep.steps["step"])
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary_section = reader.get_summary() if summary_crc_ok(f) else None
            if summary_section is not None:
                start = end = None
                counts = summary_section.statistics.channel_message_counts if summary_section.statistics else {}
                steps_channel = [c.id for c in summary_section.channels.values() if c.topic == "/objnav/step"]
                for schema, channel, message in reader.iter_messages(topics=["/objnav/episode", "/objnav/summary"],
                                                                     log_time_order=False):
                    if channel.topic == "/objnav/episode":
                        start = rs.EpisodeStart.FromString(message.data)
                    else:
                        end = rs.EpisodeSummary.FromString(message.data)
                if start is not None and start.record_id and start.episode_id:
                    meta = _header_meta(path, start)
                    n = sum(counts.get(c, 0) for c in steps_channel)
                    return meta, (_message_dict(end) if end is not None else None), n
    except (McapError, EOFError, ValueError, OSError, DecodeError, struct.error):
        pass  # no summary section (a truncated file) or one that does not check out: scan the file
    ep = read_episode(path, frames=False)
    return ep.metadata, ep.summary, len(ep.steps["step"])


def episode_files(directory: Path) -> list[Path]:
    """Complete (`*.mcap`) and truncated (`.*.mcap.part`) episode files, by name."""
    folder = directory / "episodes"
    return sorted(list(folder.glob("*.mcap")) + list(folder.glob(".*.mcap.part")), key=lambda p: p.name.lstrip("."))


def index_row(path: Path, directory: Path) -> dict:
    meta, summary, n = read_header(path)
    truncated = summary is None or summary.get("ended_by") == "truncated"  # a .part with a summary is whole
    steps = int(summary["steps"]) if summary is not None else max(n - 1, 0)
    return {
        "record_id": meta["record_id"], "episode_id": meta["episode_id"], "scene": meta["scene"],
        "target": meta["target"], "split": meta["split"], "difficulty": meta["difficulty"] or None,
        "policy": meta["policy"], "backend": meta["backend"], "steps": steps,
        "success": bool(summary["success"]) if summary is not None else False,
        "spl": float(summary["spl"]) if summary is not None else 0.0,
        "path_length": float(summary["path_length"]) if summary is not None else float("nan"),
        "shortest_path_length": float(meta["shortest_path_length"]) if meta["has_shortest_path"] else None,
        "return_total": float(summary["return_total"]) if summary is not None else float("nan"),
        "ended_by": summary["ended_by"] if summary is not None else "truncated",
        "status": "truncated" if truncated else "gaps" if summary.get("dropped_steps") else "complete",
        "file": str(path.relative_to(directory)), "bytes": path.stat().st_size,
    }


def build_index(directory: str | Path, skip_bad: bool = True,
                progress: Callable[[int, int], None] | None = None) -> tuple[pa.Table, list[str]]:
    """The index from the episode files themselves; (table, one-line problems: unreadable files and
    copies). `progress(k, n)` after each of the n files."""
    table, problems, _ = index_with_copies(directory, skip_bad, progress)
    return table, problems


def index_with_copies(directory: str | Path, skip_bad: bool = True,
                      progress: Callable[[int, int], None] | None = None
                      ) -> tuple[pa.Table, list[str], dict[str, str]]:
    """`build_index`, and the copies it left out ({file: the file kept}, `duplicate_files`)."""
    directory = Path(directory)
    rows, problems = [], []
    files = episode_files(directory)
    for k, path in enumerate(files, 1):
        try:
            rows.append(index_row(path, directory))
        except RecordingError as exc:
            if not skip_bad:
                raise
            problems.append(str(exc))
        if progress is not None:
            progress(k, len(files))
    copies = duplicate_files({r["file"]: r["record_id"] for r in rows})
    for copy, kept in copies.items():
        problems.append(f"{directory / copy}: {duplicate_detail(kept)}")
    rows = [r for r in rows if r["file"] not in copies]
    return index_table(rows, recording_id_of(directory)), problems, copies


def duplicate_files(record_ids: dict[str, str]) -> dict[str, str]:
    """Files holding an episode that another file of the recording holds too (a copy, or a .part
    beside its finished file): {file: the file kept for that episode}. The kept one is the file named
    after the episode's record id, else the first by name; an episode is indexed and read once."""
    by_record: dict[str, list[str]] = {}
    for file, record_id in record_ids.items():
        if record_id:
            by_record.setdefault(record_id, []).append(file)
    copies = {}
    for record_id, files in by_record.items():
        if len(files) > 1:
            kept = min(files, key=lambda f: (Path(f).name != f"{record_id}.mcap",
                                             Path(f).name != f".{record_id}.mcap.part", f))
            copies.update({f: kept for f in files if f != kept})
    return copies


def duplicate_detail(kept: str) -> str:
    return f"the same episode as {kept} (a copy); left out of the index and reads: remove one of the two"


class Recording:
    """A recording directory: `index` (pyarrow Table), `episodes(...)`, `episode(id)`."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if not (self.directory / "episodes").is_dir():
            if self.directory.name == "episodes" and (self.directory.parent / "recording.json").exists():
                raise RecordingError(f"{self.directory}: the episode folder of the recording {self.directory.parent}; "
                                     "pass the recording itself")
            raise RecordingError(f"{self.directory}: not a recording directory (no episodes/); "
                                 "make one with objnav-record --out DIR")
        self.problems: list[str] = []
        self._index: pa.Table | None = None

    @property
    def meta(self) -> dict:
        path = self.directory / "recording.json"
        return json.loads(path.read_text()) if path.exists() else {}

    @property
    def index(self) -> pa.Table:
        """index.parquet when it matches the files, else rebuilt from them (the files are the truth)."""
        if self._index is None:
            path = self.directory / "index.parquet"
            files = {str(p.relative_to(self.directory)) for p in episode_files(self.directory)}
            table = None
            if path.exists():
                try:
                    table = pq.read_table(path)
                except (OSError, pa.ArrowInvalid):
                    table = None
            if table is None or table.schema != INDEX_SCHEMA or set(table.column("file").to_pylist()) != files:
                table, self.problems = build_index(self.directory)
            self._index = table
        return self._index

    def select(self, scene=None, target=None, split=None, difficulty=None, success=None, policy=None,
               status=None) -> pa.Table:
        """Index rows matching every given filter (a value or a list of values)."""
        table = self.index
        for name, value in (("scene", scene), ("target", target), ("split", split), ("difficulty", difficulty),
                            ("success", success), ("policy", policy), ("status", status)):
            if value is None:
                continue
            values = value if isinstance(value, (list, tuple, set)) else [value]
            kind = table.schema.field(name).type
            if pa.types.is_dictionary(kind):  # difficulty: any string filters it (one not in it matches nothing)
                kind = kind.value_type
            try:
                value_set = pa.array(list(values), kind)
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                raise RecordingError(f"select({name}={value!r}): {name} takes {kind} values") from None
            table = table.filter(pc.is_in(table.column(name), value_set=value_set))
        return table

    def episodes(self, frames: bool = True, **filters) -> Iterator[RecordedEpisode]:
        """Decode matching episodes one at a time (streaming: one episode in memory at a time); a file
        damaged since it was indexed is skipped and its one-line reason added to `problems`."""
        for rel in self.select(**filters).column("file").to_pylist():
            try:
                ep = read_episode(self.directory / rel, frames=frames)
            except RecordingError as exc:
                self.problems.append(str(exc))
                continue
            yield ep

    def episode(self, key: str, frames: bool = True) -> RecordedEpisode:
        """By record id (file stem) or dataset episode id (the first recorded one)."""
        table = self.index
        for column in ("record_id", "episode_id"):
            hits = table.filter(pc.equal(table.column(column), key))
            if hits.num_rows:
                return read_episode(self.directory / hits.column("file")[0].as_py(), frames=frames)
        raise RecordingError(f"{self.directory}: no episode {key!r} (by record_id or episode_id)")

    def __len__(self) -> int:
        return self.index.num_rows
