"""The recorder's writer process (`RecorderOptions(writer="process")`): every episode file of a
recording made in a child process (`writer_child.py`), so its Python (protobuf messages, MCAP
records, CRCs, compression) runs on the other core under its own GIL instead of contending with
the stepping thread for this one. The stepping side copies each step's frames into shared
memory the child maps (`frame_ring`) and pickles the rest (its records) into a pipe, or a vector
env's step as one message (`step_all`). A fresh interpreter takes ~1.5 s to start.

Crash safety as the thread's: a step reaches the pipe at the latest with the next `BATCH`
messages, and an episode's last step at once, so a kill of this process loses at most the steps
in flight, never a finished episode (the child reads what the pipe holds, finishes those files,
and leaves the episodes in flight as `.part` files). An error in the child (a full disk) stops
its later work and is raised here at the next call, as the thread's; the child ignores Ctrl-C
(this process decides when it closes)."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from multiprocessing.connection import Connection

import numpy as np

from objnav_data.errors import ObjnavError
from objnav_data.recording.frame_ring import MIN_BYTES, RingArray, RingRows, RingWriter, pieces, ring_bytes
from objnav_data.recording.writer_thread import owned_array

CHILD = "objnav_data.recording.writer_child"  # the module the child runs
BATCH = 16  # messages held back at most before they go down the pipe together
PIPE_BYTES = 1 << 20  # the pipe's buffer, where Linux allows it: ~80 single 64x64 steps of slack


class WriterProcess:
    """A child process making the episode files of one recording directory, in order."""

    def __init__(self, episodes_dir: str, options, lock_fd: int | None = None) -> None:
        """`lock_fd`: the recording's writer lock, held by the child as well, so that the lock
        outlives this process while the child still writes (after a kill of this one)."""
        # a fresh interpreter on the child's module (not multiprocessing's spawn, which re-imports
        # the caller's main script, nor a fork of a process running torch's threads)
        jobs_in, jobs_out = os.pipe()
        replies_in, replies_out = os.pipe()
        _widen(jobs_out)
        self._ring = RingWriter()
        fds = (jobs_in, replies_out, self._ring.fd) + ((lock_fd,) if lock_fd is not None else ())
        self._proc = subprocess.Popen([sys.executable, "-m", CHILD, str(jobs_in), str(replies_out),
                                       str(self._ring.fd), str(self._ring.capacity),
                                       os.fspath(episodes_dir)],  # the directory too, for `ps`
                                      pass_fds=fds, stdin=subprocess.DEVNULL,
                                      env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, sys.path))})
        os.close(jobs_in)
        os.close(replies_out)
        self._jobs, self._replies_in = Connection(jobs_out, readable=False), Connection(replies_in, writable=False)
        self._pending: list[tuple] = [("open", os.fspath(episodes_dir), options)]
        self._grids: dict[int, object] = {}  # id -> grid, for grids sent once (held: their ids stay theirs)
        self.written: dict[str, int] = {}  # record id -> bytes of its finished file, as the child reports them
        self._error: BaseException | None = None
        self._syncs = self._synced = 0  # syncs asked for, and answered

    def _grid_token(self, start) -> tuple:
        """`start` without its grid, and the grid's token (the grid itself the first time)."""
        key = id(start.grid)
        first = self._grids.get(key) is not start.grid
        if first:
            self._grids[key] = start.grid
        return replace(start, grid=None), key, start.grid if first else None

    def begin(self, record_id: str, start, obs: dict, first, policy: str, seed: int) -> None:
        bare, key, grid = self._grid_token(start)
        self._put(("begin", record_id, bare, key, grid, obs, first, policy, seed), False)

    def step(self, record_id: str, action: int, obs: dict, record, end, policy_out) -> None:
        self._put(("step", record_id, action, obs, record, end, policy_out), end is not None)

    def step_all(self, record_ids: list[str], actions, obs: dict, records: list, ends: list,
                 policy: dict | None) -> None:
        """One step of several episodes in one message: their observations and policy outputs as
        arrays with a row each (pickled once, not once an episode)."""
        self._put(("step_all", record_ids, actions, obs, records, ends, policy), True)

    def abort(self, record_id: str) -> None:
        self._put(("abort", record_id), True)

    def _put(self, message: tuple, now: bool) -> None:
        self.check()
        message = self._own(message)  # first: waiting for room in the ring sends what is pending
        self._pending.append(message)
        if now or len(self._pending) >= BATCH:
            self._send()

    def _own(self, message: tuple) -> tuple:
        """`message` with its dicts' large arrays copied into the ring (a `RingArray` or, for an
        array over a quarter of the ring, `RingRows` in their place) and their other writeable
        arrays copied: the caller may reuse its buffers. A message whose pieces could not all be in
        the ring at once (with a lap's waste) travels whole in the pipe: its first pieces, unsent,
        could never be read to make room."""
        dicts = [part for part in message if type(part) is dict]
        if not dicts:
            return message
        cap = self._ring.capacity
        sizes = [ring_bytes(p) for part in dicts for v in part.values() if _large(v) for p in pieces(v, cap)]
        ring = self._ring if sizes and sum(sizes) + max(sizes) <= cap else None
        return tuple({k: self._owned(v, ring) if isinstance(v, np.ndarray) else v for k, v in part.items()}
                     if type(part) is dict else part for part in message)

    def _owned(self, array: np.ndarray, ring: RingWriter | None):
        if ring is None or not _large(array):
            return owned_array(array)
        parts = pieces(array, ring.capacity)
        if len(parts) == 1:
            return self._place(ring, array)
        return RingRows(tuple(self._place(ring, row) for row in parts))

    def _place(self, ring: RingWriter, array: np.ndarray) -> RingArray:
        while (token := ring.place(array)) is None:  # the child has not read that far yet
            if self._pending:
                self._send()  # what it has yet to read may be waiting here (this takes in its replies)
            else:
                self._replies(until_released=ring.released + 1)
        return token

    def _send(self) -> None:
        if not self._pending:
            return
        batch, self._pending = self._pending, []
        try:
            self._jobs.send(batch)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            self._died()
        self._replies()

    def _replies(self, until_synced: int = 0, until_released: int = 0) -> None:
        """Take in what the child reported (files written, how far it has read the ring, an error,
        syncs answered), waiting until it has answered `until_synced` syncs in all and read the
        ring up to `until_released`."""
        ring = self._ring
        try:
            while self._synced < until_synced or ring.released < until_released or self._replies_in.poll():
                kind, value = self._replies_in.recv()
                if kind == "released":
                    ring.released = max(ring.released, value)
                elif kind == "written":
                    self.written.update(value)
                elif kind == "error":
                    self._error = value
                else:
                    self._synced += 1
        except (EOFError, ConnectionResetError, BrokenPipeError):
            self._died()

    def _died(self) -> None:
        if self._error is None:
            try:
                code = self._proc.wait(1.0)
            except subprocess.TimeoutExpired:
                code = None
            self._error = ObjnavError(f"the recording's writer process ended unexpectedly (exit code {code}); "
                                      "the finished episodes are kept (objnav-data repair)")
        raise self._error

    def check(self) -> None:
        """Raise the child's error, if it had one."""
        if self._error is not None:
            raise self._error

    def join(self) -> None:
        """Until every message handed over is written (raises the child's error, if any)."""
        self.check()
        self._pending.append(("sync",))
        self._syncs += 1
        self._send()
        self._replies(until_synced=self._syncs)
        self.check()

    def close(self) -> None:
        """Write what is handed over, then end the child."""
        if self._proc.poll() is None:
            try:
                self._send()
                self._jobs.send(None)
            except (OSError, EOFError, ValueError, ObjnavError):  # a dead child, or its error, told already
                pass
        self._jobs.close()
        self._proc.wait()
        self._replies_in.close()
        self._ring.close()


def _large(value) -> bool:
    """An array for the ring rather than the pipe."""
    return isinstance(value, np.ndarray) and value.nbytes >= MIN_BYTES and not value.dtype.hasobject


def _widen(fd: int) -> None:
    """A deeper pipe than the 64 kB default (Linux: F_SETPIPE_SZ), so the stepping side does not
    wait for the child at every few frames; where that is refused, the default."""
    try:
        import fcntl

        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except (ImportError, OSError):
        pass
