"""Check and mend recordings: each episode file's state, and rewrites of truncated files.

States: `complete` (a finished file with its summary, possibly still named `.part` when the
recorder died between finishing and renaming it), `truncated` (a `.part` cut mid-episode, or a
repaired one: its complete steps are readable), `corrupt` (not an objnav episode, or nothing
readable). `repair` renames whole `.part` files and rewrites cut ones into proper MCAP files with
a summary that says `ended_by: truncated`, then rebuilds the index.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from objnav_data.recording import schema as rs
from objnav_data.recording.mcap_scan import scan
from objnav_data.recording.mcap_write import McapWriter
from objnav_data.recording.schema import SCHEMA_CLASSES, schema_data, summary_message, write_index
from objnav_data.recording.reader import RecordingError, build_index, episode_files, read_episode


@dataclass(frozen=True)
class FileState:
    file: str
    state: str  # complete | truncated | corrupt
    steps: int  # whole step records readable (observations, the last one included)
    detail: str = ""


def file_state(path: Path, directory: Path) -> FileState:
    rel = str(path.relative_to(directory))
    try:
        ep = read_episode(path, frames=False)
    except RecordingError as exc:
        return FileState(rel, "corrupt", 0, str(exc))
    n = len(ep.steps["step"])
    if ep.truncated:
        return FileState(rel, "truncated", n, "killed mid-episode" if path.name.endswith(".part") else "repaired")
    return FileState(rel, "complete", n, "finished but not renamed (killed at the end)" if path.name.endswith(".part")
                     else "")


def verify(directory: str | Path) -> tuple[list[FileState], bool]:
    """Every file's state, and whether index.parquet matches the files."""
    directory = Path(directory)
    states = [file_state(p, directory) for p in episode_files(directory)]
    index_ok = False
    path = directory / "index.parquet"
    if path.exists():
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
            readable = {s.file for s in states if s.state != "corrupt"}
            index_ok = set(table.column("file").to_pylist()) == readable
        except Exception:  # an unreadable index is a stale one
            index_ok = False
    return states, index_ok


def repair_file(path: Path) -> Path:
    """Rewrite a truncated `.part` as `NAME.mcap` with its readable messages and a summary."""
    ep = read_episode(path, frames=False)
    final = path.with_name(path.name.lstrip(".").removesuffix(".part"))
    if not ep.truncated:  # finished, killed before the rename: the file is whole
        os.replace(path, final)
        return final
    tmp = final.with_name(f".{final.name}.repair")
    steps = ep.steps
    n_actions = int((steps["action"] >= 0).sum()) if len(steps["action"]) else 0
    summary = summary_message(success=False, spl=0.0, steps=n_actions, ended_by="truncated",
                              path_length=float(steps["path_length"][-1]) if n_actions else 0.0,
                              return_total=float(steps["reward"].sum()) if n_actions else 0.0,
                              return_intrinsic=float(steps["r_intrinsic"].sum()) if n_actions else 0.0,
                              shortest_path_length=float(ep.metadata.get("shortest_path_length", 0.0)),
                              cells_visited=int(steps["cells_visited"][-1]) if len(steps["step"]) else 0,
                              target_seen=bool(steps["target_seen"].any()) if len(steps["step"]) else False)
    # the same scan and writer as reading and recording; payloads go across without copies
    with scan(path) as messages, open(tmp, "wb", buffering=0) as dst:
        w = McapWriter(dst, library="objnav repair")
        channels: dict[str, int] = {}
        last_t = 0
        for k, (topic, schema, data, log_time) in enumerate(messages):
            if topic not in channels:
                cls = SCHEMA_CLASSES.get(schema)
                if cls is None:
                    raise RecordingError(f"{path}: channel {topic!r} has schema {schema!r}, not one of an "
                                         "objnav episode; not repaired")
                channels[topic] = w.register_channel(topic, "protobuf",
                                                     w.register_schema(schema, "protobuf", schema_data(cls)))
            w.add_message(channels[topic], log_time, data, log_time, k)
            last_t = log_time
            if k % 256 == 255:
                w.flush()
        if "/objnav/summary" not in channels:
            channels["/objnav/summary"] = w.register_channel(
                "/objnav/summary", "protobuf", w.register_schema("objnav.EpisodeSummary", "protobuf",
                                                                 schema_data(rs.EpisodeSummary)))
        t = max(last_t, time.time_ns())
        w.add_message(channels["/objnav/summary"], t, summary.SerializeToString(), t)
        w.finish()
    os.replace(tmp, final)
    path.unlink()
    return final


def repair(directory: str | Path) -> tuple[list[Path], list[str]]:
    """Repair every truncated `.part`, rebuild the index; (repaired files, problems left)."""
    directory = Path(directory)
    repaired, problems = [], []
    for path in episode_files(directory):
        if not path.name.endswith(".part"):
            continue
        try:
            repaired.append(repair_file(path))
        except RecordingError as exc:
            problems.append(str(exc))
    table, more = build_index(directory)
    write_index(directory, table.to_pylist())
    return repaired, problems + more
