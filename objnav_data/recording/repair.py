"""Check and mend recordings: each episode file's state, and rewrites of cut or damaged files.

States of a file: `complete` (intact, with its summary; possibly still named `.part` when the
recorder died between finishing and renaming it), `repaired` (an intact file that a repair wrote:
a cut episode's whole steps, or an episode with damaged chunks dropped), `truncated` (a `.part`
cut mid-episode: its whole steps are readable), `damaged` (a CRC or structure that does not check
out, or a finished `.mcap` cut short), `corrupt` (not an objnav episode, or no episode header left).
`repair` renames whole `.part` files, rewrites cut and damaged ones from their intact chunks into
proper MCAP files (a summary saying `ended_by: truncated` when the end was lost, `dropped_steps`
when steps in the middle were), removes `.part` files that hold no episode header (an episode
lost at its start: re-record it), and rebuilds the index.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import pyarrow.parquet as pq

from objnav_data.recording import schema as rs
from objnav_data.recording.lock import WriterLock
from objnav_data.recording.mcap_scan import scan
from objnav_data.recording.mcap_write import McapWriter
from objnav_data.recording.reader import (RecordedEpisode, RecordingError, duplicate_detail, duplicate_files,
                                          episode_files, index_with_copies, read_episode)
from objnav_data.recording.schema import SCHEMA_CLASSES, schema_data, summary_message, write_index

OK_STATES = ("complete", "repaired")


@dataclass(frozen=True)
class FileState:
    file: str
    state: str  # complete | repaired | truncated | damaged | corrupt | duplicate
    steps: int  # whole step records readable (observations, the last one included)
    detail: str = ""


@dataclass
class RepairReport:
    repaired: list[tuple[Path, str]] = field(default_factory=list)  # (new file, what was done or dropped)
    removed: list[tuple[str, str]] = field(default_factory=list)  # (file, why): episodes lost, to re-record
    left: list[str] = field(default_factory=list)  # one line per file that could not be mended

    @property
    def ok(self) -> bool:
        return not self.left


def _is_part(path: Path) -> bool:
    return path.name.endswith(".part")


def file_state(path: Path, directory: Path) -> FileState:
    return _read_state(path, directory)[0]


def _read_state(path: Path, directory: Path) -> tuple[FileState, RecordedEpisode | None]:
    """The file's state and what was read of it (None for a corrupt file)."""
    rel = str(path.relative_to(directory))
    try:
        ep = read_episode(path, frames=False, salvage=True)
    except RecordingError as exc:
        return FileState(rel, "corrupt", 0, str(exc).removeprefix(f"{path}: ")), None
    return _state(ep, path, rel), ep


def _state(ep: RecordedEpisode, path: Path, rel: str) -> FileState:
    n = len(ep.steps["step"])
    if ep.integrity == "damaged" or (ep.integrity == "cut" and not _is_part(path)):
        return FileState(rel, "damaged", n, ep.problems[0])
    if ep.integrity == "cut":
        return FileState(rel, "truncated", n, "killed mid-episode" if ep.summary is None else "killed while finishing")
    if _is_part(path):
        return FileState(rel, "complete", n, "finished but not renamed (killed at the end)")
    if ep.truncated or (ep.summary or {}).get("dropped_steps"):
        lost = (ep.summary or {}).get("dropped_steps", 0)
        return FileState(rel, "repaired", n, f"{lost} steps lost to damage" if lost else "cut episode, repaired")
    return FileState(rel, "complete", n)


def verify(directory: str | Path, on_file: Callable[[FileState, int, int], None] | None = None
           ) -> tuple[list[FileState], bool]:
    """Every file's state, and whether index.parquet lists exactly the readable files, at their sizes.
    `on_file(state, k, n)` is called as each file is checked (the k-th of n), for progress; a copy
    is found once all are read, so it is `complete` there and `duplicate` in the states returned."""
    directory = Path(directory)
    files = episode_files(directory)
    states, record_ids = [], {}
    for k, p in enumerate(files, 1):
        state, ep = _read_state(p, directory)
        states.append(state)
        if ep is not None and state.state in OK_STATES:
            record_ids[state.file] = ep.metadata.get("record_id", "")
        if on_file is not None:
            on_file(state, k, len(files))
    copies = duplicate_files(record_ids)  # told once every file is read: the kept one may come later
    states = [replace(s, state="duplicate", detail=duplicate_detail(copies[s.file])) if s.file in copies else s
              for s in states]
    path = directory / "index.parquet"
    if not path.exists():
        return states, False
    try:
        table = pq.read_table(path, columns=["file", "bytes"])
    except Exception:  # an unreadable index is a stale one (pyarrow raises several kinds)
        return states, False
    files = table.column("file").to_pylist()
    listed = dict(zip(files, table.column("bytes").to_pylist()))
    readable = {s.file: (directory / s.file).stat().st_size for s in states if s.state in OK_STATES}
    return states, len(files) == len(listed) and listed == readable


def _salvage_summary(ep: RecordedEpisode, dropped: int):
    """The summary a mended file ends with: the episode's own when it survived, else one saying truncated."""
    if ep.summary is not None:
        m = rs.EpisodeSummary(**ep.summary)
        m.dropped_steps = dropped
        return m
    steps = ep.steps
    n = len(steps["step"])
    n_actions = int((steps["action"] >= 0).sum()) if n else 0
    return summary_message(success=False, spl=0.0, steps=n_actions, ended_by="truncated",
                           path_length=float(steps["path_length"][-1]) if n else 0.0,
                           return_total=float(steps["reward"].sum()) if n else 0.0,
                           return_intrinsic=float(steps["r_intrinsic"].sum()) if n else 0.0,
                           shortest_path_length=float(ep.metadata.get("shortest_path_length", 0.0)),
                           cells_visited=int(steps["cells_visited"][-1]) if n else 0,
                           target_seen=bool(steps["target_seen"].any()) if n else False, dropped_steps=dropped)


def repair_file(path: Path, ep: RecordedEpisode | None = None) -> tuple[Path, str]:
    """Rewrite a cut or damaged file as `NAME.mcap` from its intact chunks; (the file, what was done).
    `ep`: the file as `read_episode(path, frames=False, salvage=True)` gave it, when already read."""
    ep = ep if ep is not None else read_episode(path, frames=False, salvage=True)
    final = path.with_name(path.name.lstrip(".").removesuffix(".part"))
    if ep.integrity == "complete":  # finished, killed before the rename: the file is whole
        os.replace(path, final)
        return final, "renamed (finished, killed before the rename)"
    dropped = sum(b - a - 1 for a, b in ep.gaps)
    tmp = final.with_name(f".{final.name}.repair")
    summary = _salvage_summary(ep, dropped)
    try:
        # the same scan and writer as reading and recording; intact payloads go across without copies
        with scan(path) as messages, open(tmp, "wb", buffering=0) as dst:
            w = McapWriter(dst, library="objnav repair")
            channels: dict[str, int] = {}
            last_t = 0
            for k, (topic, schema, data, log_time) in enumerate(messages):
                if topic == "/objnav/summary":
                    continue  # written last, with dropped_steps
                if topic not in channels:
                    cls = SCHEMA_CLASSES.get(schema)
                    if cls is None:
                        raise RecordingError(f"{path}: channel {topic!r} has schema {schema!r}, not one of an "
                                             "objnav episode; not repaired")
                    channels[topic] = w.register_channel(topic, "protobuf",
                                                         w.register_schema(schema, "protobuf", schema_data(cls)))
                w.add_message(channels[topic], log_time, data, log_time, k)
                last_t = max(last_t, log_time)
                if k % 256 == 255:
                    w.flush()
            sid = w.register_schema("objnav.EpisodeSummary", "protobuf", schema_data(rs.EpisodeSummary))
            # the summary's time is the episode's last message's: the time the episode ended, not the repair's
            w.add_message(w.register_channel("/objnav/summary", "protobuf", sid), last_t,
                          summary.SerializeToString(), last_t)
            w.finish()
            dst.flush()
            os.fsync(dst.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, final)
    if final != path:
        path.unlink()
    n = len(ep.steps["step"])
    what = [f"{n} whole steps kept"]
    if ep.summary is None:
        what.append("the end was lost (ended_by truncated)")
    if dropped:
        what.append(f"{dropped} steps dropped in damaged chunks ({', '.join(f'{a + 1}-{b - 1}' for a, b in ep.gaps)})")
    what += ep.problems[:3]
    return final, "; ".join(what)


def repair(directory: str | Path) -> RepairReport:
    """Mend every cut or damaged file, remove header-less `.part` files, rebuild the index; refused
    while a recorder holds the recording (its `.part` files are episodes in flight, not damage)."""
    directory = Path(directory)
    with WriterLock(directory, "objnav-data repair", "run repair once it has finished (its .part files are "
                                                     "episodes in flight, not damage)"):
        return _repair(directory)


def _repair(directory: Path) -> RepairReport:
    report = RepairReport()
    for path in episode_files(directory):
        state, ep = _read_state(path, directory)
        if state.state == "complete" and not _is_part(path) or state.state == "repaired":
            continue
        if state.state == "corrupt":
            if _is_part(path) and ("no objnav episode header" in state.detail or path.stat().st_size < 64):
                path.unlink()
                report.removed.append((state.file, "no episode header was written (killed at the episode's start); "
                                                   "the episode is lost: record it again"))
            else:
                report.left.append(f"{state.file}: {state.detail}")
            continue
        try:
            report.repaired.append(repair_file(path, ep))
        except RecordingError as exc:
            report.left.append(str(exc))
        except OSError as exc:
            report.left.append(f"{state.file}: not repaired: {exc.strerror or exc} (the original is kept)")
    for tmp in (directory / "episodes").glob(".*.repair"):  # left by a killed repair
        tmp.unlink(missing_ok=True)
    table, _, copies = index_with_copies(directory)
    write_index(directory, table.to_pylist())
    # copies are not mended: which one to drop is the user's call
    report.left += [f"{copy}: {duplicate_detail(kept)}" for copy, kept in copies.items()]
    return report
