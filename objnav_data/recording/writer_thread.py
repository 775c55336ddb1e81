"""The recorder's writer thread (`RecorderOptions(writer="thread")`): an episode's whole file work
(protobuf messages, CRCs, compression, writes, the header, summary and rename) runs on one
thread per recording, in order, so the stepping thread only hands a step over. Frames the caller
may overwrite (writeable arrays) are copied at the hand-off; read-only ones (the simulators'
frames) are kept as they are. At most `DEPTH` jobs wait: a kill loses at most those steps, and
a writer slower than the env holds the env back instead of growing without bound. An error on
the thread (a full disk) stops its later jobs and is raised in the caller at its next call."""

from __future__ import annotations

import queue
import threading
from typing import Callable

import numpy as np

DEPTH = 16  # jobs (steps, mostly) waiting for the thread at most


class WriterThread:
    """One thread running the jobs handed to it in order."""

    def __init__(self, depth: int = DEPTH) -> None:
        self._jobs: queue.Queue = queue.Queue(depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="objnav-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                if self._error is None:
                    job()
            except BaseException as exc:  # kept for the caller: it decides what the error means
                self._error = exc
            finally:
                self._jobs.task_done()

    def check(self) -> None:
        """Raise the thread's error, if a job failed."""
        if self._error is not None:
            raise self._error

    def submit(self, job: Callable[[], object]) -> None:
        self.check()
        self._jobs.put(job)

    def join(self) -> None:
        """Until every job handed over has run (raises the thread's error, if any)."""
        self._jobs.join()
        self.check()

    def close(self) -> None:
        """Run what is queued, then end the thread."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join()


def owned(values: dict | None) -> dict | None:
    """`values` with every writeable array copied (the caller may reuse its buffers)."""
    if values is None:
        return None
    return {k: np.array(v) if isinstance(v, np.ndarray) and v.flags.writeable else v for k, v in values.items()}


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
