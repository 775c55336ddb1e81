"""A recording's writer in its own process, so that recording costs the stepping loop almost nothing.

The stepping process copies each frame into a ring of shared-memory slots (7 us at 224x224) and
sends the typed records through a pipe (4 us pickled); the writer process builds the messages,
CRCs, compresses and writes the files with the same `EpisodeWriter` as inline recording, on the
other core. A full ring makes the stepping process wait (back-pressure, never a dropped step).
Index rows are built on the stepping side from the env's records, so nothing waits for a file;
their byte counts arrive from the writer when its files are written. If the stepping process dies
(SIGKILL included) the writer sees its pipe close, leaves the episodes in flight as `.part` files
with every step it received, and exits; a writer that dies is reported at the next call.
"""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np

from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord
from objnav_data.errors import ObjnavError

SLOTS = 16  # frames in flight between the two processes


def _serve(conn, results, shm_name: str, shape: tuple, directory: str, options, free, writer_class) -> None:
    """The writer process: receive records and frames, write the episode files (`writer_class` is
    `RecordingWriter`, handed over rather than imported: the writer module is the one that uses this)."""
    shm = shared_memory.SharedMemory(name=shm_name)
    ring = np.ndarray((SLOTS, *shape), np.uint8, buffer=shm.buf)
    writer = writer_class(directory, options, index_every=0)  # no meta: the stepping side owns the lock
    episodes: dict = {}

    def frame(obs: dict, slot: int) -> dict:
        obs = dict(obs)
        obs["rgb"] = ring[slot].copy()
        free.release()
        return obs

    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:  # the stepping process is gone: keep what was received
                break
            kind = msg[0]
            if kind == "begin":
                _, eid, start, obs, slot, first, policy, seq, seed = msg
                episodes[eid] = writer.begin(start, frame(obs, slot), first, policy, seq, seed)
            elif kind == "step":
                _, eid, action, obs, slot, record, end, policy_out = msg
                if episodes[eid].step(action, frame(obs, slot), record, end, policy_out):
                    episode = episodes.pop(eid)
                    writer.finished(episode)
                    writer.drain()
                    results.send(("bytes", eid, episode.bytes))
            elif kind == "abort":
                episodes.pop(msg[1]).abort()
            elif kind == "close":
                break
    except BaseException as exc:  # reported to the stepping side, one line
        results.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        for episode in episodes.values():
            episode.abort()
        writer.shutdown()
        try:
            results.send(("closed",))
        except OSError:
            pass
        ring = None
        shm.close()


class RemoteEpisode:
    """The stepping side of one episode: `step()` as `EpisodeWriter.step`."""

    def __init__(self, owner: "WriterProcess", eid: int, record_id: str, start: EpisodeStart, policy: str) -> None:
        self.owner, self.eid, self.record_id, self.start, self.policy = owner, eid, record_id, start, policy
        self.end: EpisodeEnd | None = None
        self.last: StepRecord | None = None
        self.bytes: int | None = None

    def step(self, action: int, obs: dict, record: StepRecord, end: EpisodeEnd | None = None,
             policy_out: dict | None = None) -> bool:
        slot, rest = self.owner.put_frame(obs)
        self.owner.send(("step", self.eid, int(action), rest, slot, record, end, policy_out))
        self.last, self.end = record, end
        return end is not None

    def abort(self) -> None:
        self.owner.send(("abort", self.eid))

    def wait(self) -> None:
        self.owner.drain()

    def index_row(self) -> dict:
        ep, end = self.start.episode, self.end
        return {"record_id": self.record_id, "episode_id": ep.id, "scene": ep.scene, "target": ep.object_type,
                "split": ep.split, "difficulty": self.start.difficulty, "policy": self.policy,
                "backend": self.start.config.sim, "steps": end.episode_length, "success": end.success,
                "spl": end.spl, "path_length": self.last.path_length,
                "shortest_path_length": ep.shortest_path_length, "return_total": end.return_total,
                "ended_by": end.ended_by, "status": "complete", "file": f"episodes/{self.record_id}.mcap",
                "bytes": self.bytes}


class WriterProcess:
    """The stepping side: a ring of frame slots, a pipe of records, and the writer process."""

    def __init__(self, directory: Path, options, writer_class) -> None:
        from dataclasses import replace

        self.directory, self.options = Path(directory), replace(options, writer="inline")
        self.writer_class = writer_class
        self._proc = self._conn = self._results = self._shm = None
        self._eid = 0
        self._waiting: dict[int, RemoteEpisode] = {}  # finished here, their bytes not reported yet

    def _start(self, shape: tuple) -> None:
        ctx = mp.get_context("spawn")
        self._shape = shape
        self._shm = shared_memory.SharedMemory(create=True, size=SLOTS * int(np.prod(shape)))
        self._ring = np.ndarray((SLOTS, *shape), np.uint8, buffer=self._shm.buf)
        self._free = ctx.Semaphore(SLOTS)
        self._next = 0
        self._conn, child_conn = ctx.Pipe()
        child_results, self._results = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child_conn, child_results, self._shm.name, shape,
                                                      str(self.directory), self.options, self._free,
                                                      self.writer_class),
                                 daemon=True, name="objnav-writer")
        self._proc.start()
        child_conn.close()
        child_results.close()

    def put_frame(self, obs: dict) -> tuple[int, dict]:
        rgb = obs["rgb"]
        if self._proc is None:
            self._start(tuple(rgb.shape))
        if tuple(rgb.shape) != self._shape:
            raise ObjnavError(f"frames changed size ({self._shape} -> {tuple(rgb.shape)}) within a recording")
        while not self._free.acquire(timeout=1.0):  # the writer is behind: wait for it (back-pressure)
            self.poll()
            if not self._proc.is_alive():
                raise ObjnavError("the recording's writer process died; finished episodes are kept (objnav-data "
                                  "repair the recording)")
        slot = self._next
        self._next = (self._next + 1) % SLOTS
        self._ring[slot] = rgb
        return slot, {k: v for k, v in obs.items() if k != "rgb"}

    def send(self, msg: tuple) -> None:
        try:
            self._conn.send(msg)
        except (BrokenPipeError, OSError):
            self.poll()
            raise ObjnavError("the recording's writer process is gone; finished episodes are kept") from None

    def begin(self, record_id: str, start: EpisodeStart, obs: dict, first: StepRecord, policy: str, seq: int,
              seed: int) -> RemoteEpisode:
        eid, self._eid = self._eid, self._eid + 1
        slot, rest = self.put_frame(obs)
        self.send(("begin", eid, start, rest, slot, first, policy, seq, seed))
        return RemoteEpisode(self, eid, record_id, start, policy)

    def finished(self, episode: RemoteEpisode) -> dict:
        self._waiting[episode.eid] = episode
        self.poll()
        return episode.index_row()

    def poll(self, block: bool = False) -> None:
        """Take in what the writer reported: byte counts, an error."""
        while self._results is not None and (block or self._results.poll()):
            try:
                msg = self._results.recv()
            except EOFError:
                self._results = None
                return
            if msg[0] == "bytes":
                episode = self._waiting.pop(msg[1], None)
                if episode is not None:
                    episode.bytes = msg[2]
            elif msg[0] == "error":
                raise ObjnavError(f"the recording's writer failed: {msg[1]}")
            elif msg[0] == "closed":
                self._results = None
                return
            if block and not self._waiting:
                return

    def drain(self) -> None:
        """Until every finished episode's file is written."""
        if self._waiting:
            self.poll(block=True)

    def close(self) -> None:
        if self._proc is None:
            return
        try:
            self.drain()
            self.send(("close",))
            self.poll(block=True)
        finally:
            self._proc.join(timeout=30)
            self._ring = None
            self._shm.close()
            self._shm.unlink()
            self._proc = None
