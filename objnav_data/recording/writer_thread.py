"""The recorder's writer thread (`RecorderOptions(writer="thread")`): an episode's whole file work
(protobuf messages, CRCs, compression, writes, the header, summary and rename) runs on one
thread per recording, in order, so the stepping thread only hands a step over. Frames the caller
may overwrite (writeable arrays) are copied at the hand-off; read-only ones (the simulators'
frames) are kept as they are. At most `DEPTH` jobs wait: a kill loses at most those steps, and
a writer slower than the env holds the env back instead of growing without bound. An error on
the thread (a full disk) stops its later jobs and is raised in the caller at its next call.

The hand-off is a deque append, and the thread, while it has had work in the last `PARK_S`,
looks for more every `POLL_S` instead of being woken: a `queue.Queue` put, get and task_done per
step (Python on both threads and a futex wake each) cost the stepping side +5-7% at 224x224
against +1-4% for the deque (bench/record_speed.py, "overhead split", hand-off only). Idle longer,
it parks on an event that the next hand-off sets."""

from __future__ import annotations

import collections
import threading
import time
from typing import Callable

import numpy as np

DEPTH = 16  # jobs (steps, mostly) waiting for the thread at most
POLL_S = 0.0002  # the thread looks for jobs this often while busy
PARK_S = 0.05  # and parks after this long without one


class WriterThread:
    """One thread running the jobs handed to it in order."""

    def __init__(self, depth: int = DEPTH) -> None:
        self._depth = depth
        self._jobs: collections.deque = collections.deque()  # append and popleft are atomic
        self._submitted = self._done = 0  # each counted by one thread only
        self._parked = False
        self._wake = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="objnav-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        jobs, idle_since = self._jobs, time.monotonic()
        while True:
            if not jobs:
                if time.monotonic() - idle_since < PARK_S:
                    time.sleep(POLL_S)
                    continue
                self._parked = True
                if not jobs:  # a job handed over after this check sets the event
                    self._wake.wait()
                self._wake.clear()
                self._parked = False
                continue
            job = jobs.popleft()
            if job is None:
                return
            try:
                if self._error is None:
                    job()
            except BaseException as exc:  # kept for the caller: it decides what the error means
                self._error = exc
            self._done += 1
            idle_since = time.monotonic()

    def check(self) -> None:
        """Raise the thread's error, if a job failed."""
        if self._error is not None:
            raise self._error

    def submit(self, job: Callable[[], object]) -> None:
        self.check()
        self._jobs.append(job)
        self._submitted += 1
        if self._parked:
            self._wake.set()
        while len(self._jobs) > self._depth and self._thread.is_alive():
            time.sleep(POLL_S)

    def join(self) -> None:
        """Until every job handed over has run (raises the thread's error, if any)."""
        if self._parked:
            self._wake.set()
        while self._done < self._submitted and self._thread.is_alive():
            time.sleep(POLL_S)
        self.check()

    def close(self) -> None:
        """Run what is queued, then end the thread."""
        if self._thread.is_alive():
            self._jobs.append(None)
            self._wake.set()
            self._thread.join()


def owned(values: dict | None) -> dict | None:
    """`values` with every writeable array copied (the caller may reuse its buffers)."""
    if values is None:
        return None
    return {k: owned_array(v) if isinstance(v, np.ndarray) else v for k, v in values.items()}


def owned_array(array: np.ndarray) -> np.ndarray:
    """`array` copied if the caller could change it, else itself (a read-only frame stays as it is)."""
    return np.array(array) if array.flags.writeable else array


class BackgroundEpisode:
    """An `EpisodeWriter` made and driven on a `WriterThread`, with the same methods."""

    def __init__(self, thread: WriterThread, record_id: str, make: Callable[[], object],
                 row: Callable[[object, object], dict]) -> None:
        self.record_id = record_id
        self._thread, self._row = thread, row
        self._writer = None
        self._end = self._last = None

        def start() -> None:
            self._writer = make()
        thread.submit(start)

    def step(self, action: int, obs: dict, record, end=None, policy_out: dict | None = None) -> bool:
        obs, policy_out = owned(obs), owned(policy_out)
        self._thread.submit(lambda: self._writer.step(action, obs, record, end, policy_out))
        if end is not None:
            self._end, self._last = end, record
        return end is not None

    def index_row(self) -> dict:
        """The episode's index row, from its end (known before the file is written; `bytes` None)."""
        return self._row(self._end, self._last)

    @property
    def bytes(self) -> int | None:
        return None if self._writer is None else self._writer.bytes

    def abort(self) -> None:
        try:
            self._thread.submit(lambda: self._writer.abort())
            self._thread.join()
        except Exception:  # what a crash would leave: the file as far as it got
            pass
