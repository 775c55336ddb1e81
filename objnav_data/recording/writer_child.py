"""The writer process's side (`writer_process.WriterProcess` runs this module in an isolated
interpreter with the arguments JOBS_FD REPLIES_FD RING_FD RING_BYTES DIR): batches of
messages from the pipe, their frames from the shared ring (`frame_ring`), turned into episode files
by `EpisodeWriter`s, in order, until told to stop or the parent is gone.

The child never sleeps in a read of the pipe: it looks into it and, finding nothing, sleeps on a
timer (from 0.5 up to 4 ms). A write into a pipe whose reader is asleep in it wakes that reader,
and on this VM that cost the stepping side 29 us a write at the median and 190 at the 90th
percentile, against 9 and 17 with a reader on a timer (/tmp script, 3,000 writes of 4 kB)."""

from __future__ import annotations

import os
import signal
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path

from objnav_data.env.records import EpisodeStart
from objnav_data.errors import ObjnavError
from objnav_data.recording.frame_ring import RingReader
from objnav_data.recording.writer import EpisodeWriter, batch_row

IDLE_SLEEP = (0.0005, 0.004)  # seconds the child sleeps when the pipe is empty: first, and at most


def _serve(jobs: Connection, replies: Connection, ring: RingReader) -> None:
    """The child: run the batches of messages until told to stop or the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when the recording closes

    def say(message: tuple) -> None:
        try:
            replies.send(message)
        except OSError:  # the parent is gone; the next read ends the loop
            return
        ring.replied()  # after the reply is in the pipe: the parent reads it when it sees the count

    def advance(record_id: str, action: int, obs: dict, record, end, policy_out) -> None:
        """One step of an episode; a finished file's size is reported with the batch."""
        w = writers[record_id]
        if w.step(action, obs, record, end, policy_out):
            written[record_id] = w.bytes
            del writers[record_id]

    directory = options = None
    writers: dict[str, EpisodeWriter] = {}
    written: dict[str, int] = {}  # files finished since the last report: record id -> bytes
    sent: dict[int, object] = {}  # token -> what was sent once (grids, configs)
    scene_headers: dict = {}
    error = None
    nap = IDLE_SLEEP[0]
    while True:
        try:
            if not jobs.poll():  # (at the parent's end of the pipe, poll says there is: recv ends it)
                time.sleep(nap)
                nap = min(2 * nap, IDLE_SLEEP[1])
                continue
            nap = IDLE_SLEEP[0]
            batch = jobs.recv()
        except (EOFError, OSError):  # the parent is gone: what it sent is written
            break
        if batch is None:
            break
        # the batch's frames copied out of the ring at once: its room is given back before the work
        batch = [ring.restore(message) for message in batch]
        written.clear()
        for message in batch:
            kind = message[0]
            if kind == "open":
                directory, options = Path(message[1]), message[2]
                continue
            if kind == "sync":
                if written:
                    say(("written", written))
                written.clear()
                say(("synced", None))
                continue
            if error is not None:
                continue
            try:
                if kind == "step":
                    advance(*message[1:])
                elif kind == "step_all":
                    _, ids, actions, obs, records, ends, policy = message
                    for i, record_id in enumerate(ids):
                        advance(record_id, int(actions[i]), batch_row(obs, i), records[i], ends[i],
                                batch_row(policy, i))
                elif kind == "begin":
                    _, record_id, fields, grid, config, obs, first, policy, seed = message
                    episode, difficulty, horizon, noise_seed, targets = fields
                    start = EpisodeStart(episode=episode, difficulty=difficulty, start_horizon=horizon,
                                         noise_seed=noise_seed, grid=_known(sent, grid), targets=targets,
                                         config=_known(sent, config))
                    writers[record_id] = EpisodeWriter(directory, record_id, start, obs, first, policy, options,
                                                       seed, scene_headers)
                elif kind == "abort":
                    w = writers.pop(message[1], None)
                    if w is not None:
                        w.abort()
            except BaseException as exc:  # reported; later work stops, as the writer thread's does
                error = exc
                say(("error", _picklable(exc)))
        if written:
            say(("written", written))
    for w in writers.values():  # episodes in flight stay as readable .part files
        w.abort()
    say(("closed", None))  # the parent returns from its close on this, not on the exit
    replies.close()


def _known(sent: dict, token: tuple):
    """What a `WriterProcess._once` token stands for: sent with it the first time, known after."""
    key, value = token
    if value is not None:
        sent[key] = value
    return sent[key]


def _picklable(exc: BaseException) -> BaseException:
    """The child's error as it can cross the pipe (an OSError keeps its errno and message)."""
    if isinstance(exc, OSError):
        return OSError(exc.errno, exc.strerror or str(exc), exc.filename)
    return ObjnavError(f"the recording's writer process failed: {type(exc).__name__}: {exc}")


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False),
           RingReader(int(sys.argv[3]), int(sys.argv[4])))
    # every file is closed and the replies are sent: skip the interpreter's teardown (~150 ms with
    # numba loaded), which the recorder's close would wait for
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
