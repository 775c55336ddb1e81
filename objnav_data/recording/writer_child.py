"""The writer process's side (`writer_process.WriterProcess` runs this module in an isolated
interpreter with the arguments JOBS_FD REPLIES_FD RING_FD RING_BYTES LOG_FD PARENT_PID DIR): the
messages published in the shared log (`step_log`), their frames from the shared ring
(`frame_ring`), turned into episode files by `EpisodeWriter`s, and the recording's index, in order,
until told to stop or the parent is gone (then what the log holds is written first).

The child never sleeps in a read: finding the log empty, it sleeps on a timer (from 0.2 up to 2
ms). A write into a pipe whose reader is asleep in it wakes that reader, and on this VM that cost
the stepping side 29 us a write at the median and 190 at the 90th percentile (/tmp script, 3,000
writes of 4 kB); the log needs no write at all."""

from __future__ import annotations

import math
import os
import pickle
import signal
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path

from objnav_data.env.records import StepRecord
from objnav_data.errors import ObjnavError
from objnav_data.recording.frame_ring import RingArray, RingReader
from objnav_data.recording.schema import IndexFile, index_table, parquet_bytes
from objnav_data.recording.step_log import (BREAKDOWN_KEYS, K_BEGIN, K_PICKLED, K_STEP, LogReader, frame_shapes,
                                            read_begin, read_end)
from objnav_data.recording.episode_writer import EpisodeWriter, batch_row

IDLE_SLEEP = (0.0002, 0.002)  # seconds the child sleeps when the log is empty: first, and at most
REPORT_EVERY = 32  # files written before the child reports their sizes unasked (also when idle for a while:
# reporting at every idle moment, most often between two env steps, had the stepping side read a reply an episode)


def _serve(jobs: Connection, replies: Connection, ring: RingReader, log: LogReader, parent: int) -> None:
    """The child: run the published messages until told to stop or the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when the recording closes

    def say(message: tuple) -> None:
        try:
            replies.send(message)
        except OSError:  # the parent is gone; the log tells the rest
            return
        ring.replied()  # after the reply is in the pipe: the parent reads it when it sees the count

    def report(kind: str = "written") -> None:
        """The sizes of the files finished since the last report, in a reply of `kind` (a sync's
        answer and the close carry them: one wake-up of the parent, not two; "written" only when
        there are some)."""
        if written or kind != "written":
            say((kind, dict(written)))
            written.clear()

    def advance(record_id: str, action: int, obs: dict, record, end, policy_out) -> None:
        """One step of an episode; a finished file's size is reported later, with others."""
        w, number = writers[record_id]
        if w.step(action, obs, record, end, policy_out):
            written[record_id] = w.bytes
            del writers[record_id], numbers[number]
            if len(written) >= REPORT_EVERY:
                report()

    directory = options = index = None
    writers: dict[str, tuple[EpisodeWriter, int]] = {}  # record id in flight -> its writer, its number in the log
    numbers: dict[int, tuple[str, dict]] = {}  # its number -> its record id, its frames' shapes (packed steps)
    written: dict[str, int] = {}  # files finished and not reported yet: record id -> bytes
    known: dict[int, object] = {}  # key -> what was sent once under it (grids, configs)
    scene_headers: dict = {}
    error = None
    nap = IDLE_SLEEP[0]
    while True:
        if log.tail == log.published:
            if nap == IDLE_SLEEP[1]:  # idle for ~3 ms: the stepping side is not stepping
                report()
            if os.getppid() != parent and log.tail == log.published:  # gone, and all it published is done
                break
            time.sleep(nap)
            nap = min(2 * nap, IDLE_SLEEP[1])
            continue
        nap = IDLE_SLEEP[0]
        kind = log.kind()
        if kind == K_STEP:
            message = _step(*log.step(), numbers, ring)
        elif kind == K_BEGIN:
            message = _begin(log.begin(), ring, known)
        elif kind == K_PICKLED:
            offset, n, end = log.pickled()
            message = ring.restore(pickle.loads(ring.bytes_at(offset, n)))
            ring.release(end)  # after the message's frames were taken out
        else:  # down the pipe, in its turn
            try:
                message = ring.restore(pickle.loads(jobs.recv_bytes()))
            except (EOFError, OSError):  # the parent died sending it: nothing after it was published
                break
        log.read()
        if message is None:
            break
        kind = message[0]
        if kind == "open":
            directory, options = Path(message[1]), message[2]
            index = IndexFile(directory.parent)
            _warm_index()
            continue
        if kind == "known":
            known[message[1]] = message[2]
            continue
        if kind == "sync":
            report("synced")
            continue
        if error is not None:
            continue
        try:
            if kind == "step":
                advance(*message[1:])
            elif kind == "step_all":
                _, ids, actions, obs, records, ends, policy = message
                for i, record_id in enumerate(ids):
                    advance(record_id, int(actions[i]), batch_row(obs, i), records[i], ends[i], batch_row(policy, i))
            elif kind == "begin":
                _, record_id, number, start, obs, first, policy, seed = message
                start.grid, start.config = known[start.grid], known[start.config]  # sent as their keys
                numbers[number] = (record_id, frame_shapes(obs))
                writers[record_id] = (EpisodeWriter(directory, record_id, start, obs, first, policy, options,
                                                    seed, scene_headers), number)
            elif kind == "index":
                _index(index, message[1], written)
            elif kind == "abort" and message[1] in writers:
                w, number = writers.pop(message[1])
                del numbers[number]
                w.abort()
        except BaseException as exc:  # reported; later work stops, as the writer thread's does
            error = exc
            say(("error", _picklable(exc)))
    for w, _ in writers.values():  # episodes in flight stay as readable .part files
        w.abort()
    report("closed")  # the parent returns from its close on this, not on the exit
    replies.close()


def _step(values: tuple, end: bytes, numbers: dict, ring: RingReader) -> tuple:
    """A packed step (`step_log.STEP`) as the message it stands for, its frames taken out of the ring."""
    (_, number, action, goal, rgb_at, rgb_end, depth_at, depth_end, step, x, y, z, rotation, horizon, success,
     visible, seen, cell, visits, visited, n_grid, path_length, geodesic, reward, *breakdown) = values
    record_id, shapes = numbers[number]
    obs = _observation(ring, shapes, goal, rgb_at, rgb_end, depth_at, depth_end)
    record = StepRecord(step, (x, y, z), rotation, horizon, success, visible, seen, cell, visits, visited, n_grid,
                        path_length, None if math.isnan(geodesic) else geodesic, reward,
                        dict(zip(BREAKDOWN_KEYS, breakdown)), None)
    return ("step", record_id, action, obs, record, read_end(end) if end else None, None)


def _observation(ring: RingReader, shapes: dict, goal: int, rgb_at: int, rgb_end: int, depth_at: int,
                 depth_end: int) -> dict:
    """A packed message's observation: its frames taken out of the ring (depth_end 0: no depth)."""
    obs = {"rgb": ring.take(RingArray(rgb_at, *shapes["rgb"], rgb_end)), "goal": goal}
    if depth_end:
        obs["depth"] = ring.take(RingArray(depth_at, *shapes["depth"], depth_end))
    return obs


def _begin(values: tuple, ring: RingReader, known: dict) -> tuple:
    """A packed begin (`step_log.BEGIN`) as the message it stands for, its frames and fields taken
    out of the ring (its frames' shapes among what was sent once, `known`)."""
    _, number, rgb_at, rgb_end, depth_at, depth_end, at, n, end = values
    record_id, start, shapes, goal, first, policy, seed = read_begin(ring.bytes_at(at, n))
    obs = _observation(ring, known[shapes], goal, rgb_at, rgb_end, depth_at, depth_end)
    ring.release(end)
    return ("begin", record_id, number, start, obs, first, policy, seed)


def _warm_index() -> None:
    """pyarrow's first conversion of Python values imports pandas (~0.3 s with the rest of its first
    use): done as the child starts, with its imports (`RecordingWriter.start` starts the child
    before the envs are made). In the first index, the stepping side waited for it on a full ring;
    in a thread beside the first episodes, it made the child lag enough that the stepping side
    waited as well (recording +22% against +15% over the bare loop, /tmp A/B at 224x224). Its first
    Parquet file made too (~4 ms more the first time)."""
    parquet_bytes(index_table([], "warm-up"))


def _index(index: IndexFile, rows: list[dict], written: dict) -> None:
    """The recording's index rewritten with `rows` added; their files are whole by now (their
    episodes' ends came before), so a row without its `bytes` yet takes them from the sizes not
    reported yet (`written`) or, reported after the row left, from its file."""
    for row in rows:
        if row["bytes"] is None:
            found = written.get(row["record_id"])
            row["bytes"] = found if found is not None else os.stat(index.directory / row["file"]).st_size
    index.add(rows)
    index.write()


def _picklable(exc: BaseException) -> BaseException:
    """The child's error as it can cross the pipe (an OSError keeps its errno and message)."""
    if isinstance(exc, OSError):
        return OSError(exc.errno, exc.strerror or str(exc), exc.filename)
    return ObjnavError(f"the recording's writer process failed: {type(exc).__name__}: {exc}")


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False),
           RingReader(int(sys.argv[3]), int(sys.argv[4])), LogReader(int(sys.argv[5])), int(sys.argv[6]))
    # every file is closed and the replies are sent: skip the interpreter's teardown (~150 ms with
    # numba loaded), which the recorder's close would wait for
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
