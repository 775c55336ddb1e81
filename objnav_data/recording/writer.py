"""Write rollouts to a recording directory: one MCAP file per episode (`episode_writer`), the
Parquet index, recording.json, and the writer lock (`RecordingWriter`).

The writer takes what any rollout loop has: the observation and the typed records an
`ObjectNavEnv` hands on (`objnav_data.env.records`: `EpisodeStart` at reset, a `StepRecord` per
observation, `EpisodeEnd` at the end), also through a vector env, so the same code records
scripted policies and training workers. Building the episode header (grid, reachable cells, the
env config) is the writer's job, not the env's. Where the files are made is `RecorderOptions.writer`'s
choice: inline, on a writer thread (`writer_thread`), or in a child process (`writer_process`).
"""

from __future__ import annotations

import functools
import json
import os
import uuid
from dataclasses import asdict
from pathlib import Path

from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord
from objnav_data.errors import ObjnavError
from objnav_data.recording.episode_writer import (EpisodeWriter, batch_row, episode_file_name, index_row,
                                                  part_file_name)
from objnav_data.recording.lock import WriterLock
from objnav_data.recording.options import RecorderOptions
from objnav_data.recording.reader import index_row as file_index_row
from objnav_data.recording.repair import repair_file
from objnav_data.recording.schema import IndexFile, recording_id_of
from objnav_data.recording.writer_process import WriterProcess
from objnav_data.recording.writer_thread import BackgroundEpisode, WriterThread, owned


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


def _fill_bytes(writing: list) -> None:
    for episode, row in writing:
        row["bytes"] = episode.bytes


def _check_records(start, first) -> None:
    if not isinstance(start, EpisodeStart) or not isinstance(first, StepRecord):
        raise ObjnavError("recording needs an ObjectNavEnv's reset records (info['episode_start'] and "
                          "info['record'])")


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
