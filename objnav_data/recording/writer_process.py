"""The recorder's writer process (`RecorderOptions(writer="process")`): every episode file of a
recording made in a child process (`writer_child.py`), so its Python (protobuf messages, MCAP
records, CRCs, compression) runs on the other core under its own GIL instead of contending with
the stepping thread for this one. The stepping side copies each step's frames into shared memory
the child maps (`frame_ring`) and publishes the step in a log of slots there (`step_log`): a single
env's step packed, its episode's begin and end too, any other message (a vector env's step, one
with policy outputs) pickled into the ring, or down a pipe when too large for it. The child writes
the recording's index as well (`index`), so the stepping side builds no Arrow table. Neither side
makes a syscall for the other in the steady state: the child naps on a timer when the log is
empty, and tells how far it has read the ring and the log, and how many replies it has sent, in
control words. Where it is built (x86-64), a packed step or begin whose frames are rgb alone is
handed over in C (`packed_handoff.c`, `HANDOFF`: the same bytes, 5-step 224x224 episodes recorded
at +6.0-7.0% against +9.6-11.7% in Python, bench/README.md, 2026-12-25); anything it declines takes
the Python path. A fresh interpreter is ready ~0.4 s after its start (its imports ~0.17 s, pyarrow's
first use ~0.1 s): `RecordingWriter.start` starts it before the envs are made.

Crash safety: a message is the child's once published, so a kill of this process loses nothing it
handed over (the child writes what the log holds, finishes those files, and leaves the episodes in
flight as `.part` files). An error in the child (a full disk) stops its later work and is raised
here at the next call, as the thread's; the child ignores Ctrl-C (this process decides when it
closes)."""

from __future__ import annotations

import _thread
import os
import pickle
import subprocess
import sys
import time
from multiprocessing.connection import Connection

import numpy as np

from objnav_data.env.records import EpisodeStart
from objnav_data.errors import ObjnavError
from objnav_data.recording.frame_ring import (HEAD, MIN_BYTES, REPLIES, RingArray, RingRows, RingWriter, pieces,
                                              ring_bytes)
from objnav_data.recording.step_log import (ORDERED, LogWriter, begin_fields, end_fields, frames_like, packable,
                                            packed_frames)
from objnav_data.recording.writer_thread import owned_array

try:  # the packed hand-off in C, where it was built (x86-64 with a compiler); else the Python path alone
    from objnav_data.recording import packed_handoff as HANDOFF
except ImportError:
    HANDOFF = None

CHILD = "objnav_data.recording.writer_child"  # the module the child runs
# ... isolated (-I: no script directory, current directory or PYTHON* variables on its path), with
# this process's path after its own: everything importable here is importable there, and a
# caller's `types.py` or `queue.py` beside its script cannot stand in for the standard library's
_START = ("import runpy, sys; sys.path += [p for p in sys.argv.pop(1).split(__import__('os').pathsep) "
          f"if p not in sys.path]; runpy.run_module({CHILD!r}, run_name='__main__', alter_sys=True)")
PIPE_BYTES = 1 << 20  # the pipe's buffer, where Linux allows it (messages too large for the ring)
SPIN = 0.02  # seconds a wait for the child's reply polls its count before sleeping in the pipe: a reply
# to a sleeping reader costs the child a wake-up and this process the time to be scheduled again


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
        self._ring, self._log = RingWriter(), LogWriter()
        fds = (jobs_in, replies_out, self._ring.fd, self._log.fd) + ((lock_fd,) if lock_fd is not None else ())
        self._proc = subprocess.Popen([sys.executable, "-I", "-c", _START, os.pathsep.join(filter(None, sys.path)),
                                       str(jobs_in), str(replies_out), str(self._ring.fd), str(self._ring.capacity),
                                       str(self._log.fd), str(os.getpid()),
                                       os.fspath(episodes_dir)],  # the directory too, for `ps`
                                      pass_fds=fds, stdin=subprocess.DEVNULL)
        os.close(jobs_in)
        os.close(replies_out)
        self._jobs, self._replies_in = Connection(jobs_out, readable=False), Connection(replies_in, writable=False)
        self._sent: dict[int, object] = {}  # id -> what `_once` has sent
        self._episodes: dict[str, tuple] = {}  # record id in flight -> its number, `frames_like`, `handoff_spec`
        self._begun = 0  # episodes begun: the next one's number in the log
        self._shapes: dict | None = None  # the last episode's `packed_frames`
        self._like: tuple | None = None  # ... as `frames_like`
        self._spec: tuple | None = None  # ... as `HANDOFF` checks them (`handoff_spec`)
        self._handoff = HANDOFF  # (this writer's, whatever the module's becomes: a bench or test may set it)
        self.written: dict[str, int] = {}  # record id -> bytes of its finished file, as the child reports them
        self.bytes = 0  # of the files the child has reported
        self._error: BaseException | None = None
        self._syncs = self._synced = 0  # syncs asked for, and answered
        self._heard = 0  # the child's replies read
        self._closed = False  # the child's last reply: every file of its closed
        self._ended = False  # close() has run
        self._publish(("open", os.fspath(episodes_dir), options))

    def begin(self, record_id: str, start, obs: dict, first, policy: str, seed: int) -> None:
        """The episode's start: its grid and config each sent once (`_once`), then in the common case
        (as a step's, `step`) its frames placed in the ring and its fields there
        (`step_log.begin_fields`); otherwise pickled (an EpisodeStart pickled whole cost ~40 us, most
        of it the config)."""
        number, self._begun = self._begun, self._begun + 1
        like, spec = self._like, self._spec  # the last episode's frames: most often this one's too
        packed = packable(obs, first, like)
        if not packed:
            self._shapes = packed_frames(obs, self._ring.capacity)
            self._like = like = frames_like(self._shapes)
            self._spec = spec = handoff_spec(like) if self._handoff is not None else None
            packed = packable(obs, first, like)
        self._episodes[record_id] = (number, like, spec)
        self._take_in()
        grid, config = self._once(start.grid), self._once(start.config)
        fields = begin_fields(record_id, start, grid, config, self._once(self._shapes), obs["goal"], first, policy,
                              seed) if packed else None
        if fields is not None and len(fields) * 4 <= self._ring.capacity:  # (else pickled whole, or piped)
            if spec is not None and self._handoff.begin(self._ring.memory, self._log.memory, number, obs, first,
                                                        fields, *spec):
                return
            frames = self._frames(obs, like)
            at = self._ring.place_bytes(fields) or self._place(self._ring, np.frombuffer(fields, np.uint8))
            log = self._log
            while not log.begin(number, frames, at):  # the log is full
                self._wait(lambda: not log.full)
            return
        start = EpisodeStart(episode=start.episode, difficulty=start.difficulty, start_horizon=start.start_horizon,
                             noise_seed=start.noise_seed, grid=grid, targets=start.targets, config=config)  # keys
        self._publish(self._own(("begin", record_id, number, start, obs, first, policy, seed)))

    def _once(self, value) -> int:
        """`value`'s key, `value` sent under it first if it was not (a scene's grid, the env's
        config: held, so that their ids stay theirs)."""
        key = id(value)
        if self._sent.get(key) is not value:
            self._sent[key] = value
            self._publish(("known", key, value))
        return key

    def step(self, record_id: str, action: int, obs: dict, record, end, policy_out) -> None:
        """A step of one episode. In the common case (its frames as at the start, within a quarter
        of the ring each; no policy outputs or RND inputs) its frames go into the ring and the rest
        is packed into a slot of the log (`step_log`), its end's fields with it; otherwise the
        message is pickled."""
        # `_take_in` and `_frames` written out: 2-3 us less a 224x224 step between env
        # steps (26.0-29.0 against 24.0-25.6 at the median, a /tmp A/B of 400 random-policy episodes)
        if self._error is not None:
            raise self._error
        ring = self._ring
        if ring.control[REPLIES] > self._heard:  # (`ring.replies`)
            self._replies()
        number, like, spec = self._episodes[record_id]
        # the end's fields for the step's slot (None: not packed, the end does not fit or policy outputs come too)
        tail = (b"" if end is None else end_fields(end)) if policy_out is None else None
        if tail is not None and spec is not None and self._handoff.step(ring.memory, self._log.memory, number, action,
                                                                        obs, record, tail, *spec):  # in C where it can
            if end is not None:
                del self._episodes[record_id]
            return
        if tail is not None and packable(obs, record, like):
            if len(like) == 1:  # rgb alone
                rgb = obs["rgb"]
                at = ring.put(rgb)
                frames = (at, ring.control[HEAD], 0, 0) if at is not None else (*self._spot(ring, rgb), 0, 0)
            else:
                frames = self._frames(obs, like)
            log = self._log
            while not log.step(number, action, obs["goal"], frames, record, tail):  # the log is full
                self._wait(lambda: not log.full)
        else:
            self._put(("step", record_id, action, obs, record, end, policy_out))
        if end is not None:
            del self._episodes[record_id]

    def _frames(self, obs: dict, like: tuple) -> tuple[int, int, int, int]:
        """A packed message's frames put in the ring: the rgb frame's offset and end, the depth's
        (0, 0: none)."""
        ring = self._ring
        return (*self._spot(ring, obs["rgb"]), *(self._spot(ring, obs["depth"]) if len(like) == 2 else (0, 0)))

    def step_all(self, record_ids: list[str], actions, obs: dict, records: list, ends: list,
                 policy: dict | None) -> None:
        """One step of several episodes in one message: their observations and policy outputs as
        arrays with a row each (pickled once, not once an episode)."""
        self._put(("step_all", record_ids, actions, obs, records, ends, policy))
        for record_id, end in zip(record_ids, ends):
            if end is not None:
                self._episodes.pop(record_id, None)

    def index(self, rows: list[dict]) -> None:
        """The recording's index, with `rows` (finished episodes') added, written by the child once
        the files before this are (their rows' `bytes` filled in there)."""
        self._put(("index", rows))

    def abort(self, record_id: str) -> None:
        self._put(("abort", record_id))
        self._episodes.pop(record_id, None)

    def _put(self, message: tuple) -> None:
        self._take_in()
        self._publish(self._own(message))

    def _take_in(self) -> None:
        """Before a message: the child's error raised, its replies read if its count says there are
        (`check` and `ring.replies` written out: an episode's begin comes this way)."""
        if self._error is not None:
            raise self._error
        if self._ring.control[REPLIES] > self._heard:
            self._replies()

    def _publish(self, message) -> None:
        """`message` pickled into the ring behind its frames and its slot published; down the pipe
        when the ring has no room for it at once (its frames, placed, may be what fills the ring:
        only the message lets the child read them) or where stores are not seen in order."""
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        token = self._ring.place_bytes(data) if ORDERED and len(data) * 4 <= self._ring.capacity else None
        log = self._log
        if token is not None:
            while not log.pickled(token):  # the log is full
                self._wait(lambda: not log.full)
            return
        while not log.piped():  # first: a message larger than the pipe's buffer is sent only as the child reads it
            self._wait(lambda: not log.full)
        try:
            self._jobs.send_bytes(data)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            self._died()

    def _own(self, message: tuple) -> tuple:
        """`message` with its dicts' large arrays copied into the ring (a `RingArray` or, for an
        array over a quarter of the ring, `RingRows` in their place) and their other writeable
        arrays copied: the caller may reuse its buffers. A message whose pieces could not all be in
        the ring at once (with a lap's waste) is pickled whole, arrays and all: its first pieces,
        unpublished, could never be read to make room."""
        dicts = [i for i, part in enumerate(message) if type(part) is dict]
        if not dicts:
            return message
        cap = self._ring.capacity
        large = [v for i in dicts for v in message[i].values() if _large(v)]
        sizes = [ring_bytes(p) for v in large for p in pieces(v, cap)] if large else None
        ring = self._ring if sizes and sum(sizes) + max(sizes) <= cap else None
        out = list(message)
        for i in dicts:
            out[i] = {k: (self._owned(v, ring) if ring is not None and _large(v) else owned_array(v))
                      if isinstance(v, np.ndarray) else v for k, v in message[i].items()}
        return tuple(out)

    def _owned(self, array: np.ndarray, ring: RingWriter):
        parts = pieces(array, ring.capacity)
        if len(parts) == 1:
            return self._place(ring, array)
        return RingRows(tuple(self._place(ring, row) for row in parts))

    def _place(self, ring: RingWriter, array: np.ndarray) -> RingArray:
        offset, end = self._spot(ring, array)
        return RingArray(offset, array.shape, array.dtype.str, end)

    def _spot(self, ring: RingWriter, array: np.ndarray) -> tuple[int, int]:
        """`array` put in the ring, once there is room for it: its offset and end."""
        while (offset := ring.put(array)) is None:  # the child has not read that far yet
            self._wait(lambda position=ring.released + 1: ring.released >= position)
        return offset, ring.control[HEAD]

    def _wait(self, ready) -> None:
        """Until `ready()`: the child is at work on what it has; a short nap between looks at its
        control words."""
        while not ready():
            self._replies()
            self.check()  # a child that failed may never read on
            if self._proc.poll() is not None:
                self._died()
            time.sleep(0.0002)

    def _replies(self, until_synced: int = 0, until_closed: bool = False) -> None:
        """Take in what the child reported (files written, an error, syncs answered, its close),
        waiting until it has answered `until_synced` syncs in all (and closed, `until_closed`). Its
        pipe is read only when the ring's count of replies says something is there."""
        ring = self._ring
        try:
            while self._synced < until_synced or ring.replies > self._heard or (until_closed and not self._closed):
                if ring.replies <= self._heard:  # waiting for it
                    deadline = time.perf_counter() + SPIN
                    while ring.replies <= self._heard and time.perf_counter() < deadline:
                        pass
                kind, value = self._replies_in.recv()
                self._heard += 1
                if kind == "error":
                    self._error = value
                    continue
                self.written.update(value)  # the files finished since its last reply: record id -> bytes
                self.bytes += sum(value.values())
                if kind == "closed":
                    self._closed = True
                elif kind == "synced":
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
        self._syncs += 1
        self._publish(("sync",))
        self._replies(until_synced=self._syncs)
        self.check()

    def end(self) -> None:
        """`join()` and `close()` in one round trip: every message handed over written, the child
        ended (raises its error, if it had one)."""
        self.close()
        self.check()

    def close(self) -> None:
        """Write what is handed over, then end the child: once it says every file of its is closed
        (episodes in flight left as `.part` files). Its exit is not waited for, nor the shared memory
        unmapped here (`_reap`, on a thread of its own): an interpreter's teardown took 9-12 ms, a
        tenth of a short recording's time (bench/record_speed.py), and the ring's unmapping ~1.3 ms."""
        if self._ended:
            return
        self._ended = True
        if self._proc.poll() is None:
            try:
                self._publish(None)
                self._replies(until_closed=True)
            except (OSError, EOFError, ValueError, ObjnavError):  # a dead child, or its error, told already
                pass
        self._jobs.close()
        self._replies_in.close()
        # a bare thread: `threading.Thread.start` waits until the thread runs, 0.3 ms when idle and
        # 0.8-1.5 ms here as the child exits on the other core, against ~0.06 ms (bench/README.md)
        _thread.start_new_thread(_reap, (self._proc, self._ring, self._log))


def _reap(proc: subprocess.Popen, ring: RingWriter, log: LogWriter) -> None:
    """After a close: the shared memory unmapped (~1.3 ms for the 8 MB ring, off the close's path)
    and the child's exit waited for."""
    ring.close()
    log.close()
    proc.wait()


def _large(value) -> bool:
    """An array for the ring rather than the pickled message."""
    return isinstance(value, np.ndarray) and value.nbytes >= MIN_BYTES and not value.dtype.hasobject


def _widen(fd: int) -> None:
    """A deeper pipe than the 64 kB default (Linux: F_SETPIPE_SZ), for the messages too large for
    the ring (and every message where stores are not seen in order); where refused, the default."""
    try:
        import fcntl

        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except (ImportError, OSError):
        pass


def handoff_spec(like: tuple | None) -> tuple | None:
    """What `HANDOFF` checks an episode's frames against, (shape, buffer format), where it packs
    them: rgb alone, of a native dtype (else None: the Python path)."""
    if like is None or len(like) != 1 or not like[0][2].isnative:
        return None
    return like[0][1], like[0][2].char
