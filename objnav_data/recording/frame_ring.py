"""Large arrays (frames) handed to the recorder's writer process through shared memory, not the pipe.

Pickled into the pipe, a 224x224 frame cost the stepping process ~220 us (a fresh 150 kB buffer
each time) and the pipe, a few frames deep, kept both processes waiting on each other. Here the
stepping side copies each large array into a ring of shared memory that the child maps as well
(a 224x224 frame: 6-7 us in a loop of placements alone, 25-45 between env steps, where the ring's
room is cold in this core's cache) and the message carries a `RingArray` in its place. The child copies the array
out as it takes the message and says how far it has read in a control word after the ring (no
syscall on either side), so the stepping side never overwrites what the child has not taken yet;
when the ring is full it waits for the child. A second control word counts the child's replies in
its pipe, so the stepping side looks into that pipe only when there is something to read.
"""

from __future__ import annotations

import mmap
import os
import tempfile
from typing import NamedTuple

import numpy as np

CAPACITY = 8 << 20  # bytes: ~55 224x224 frames, ~20 vector steps of 32 64x64 frames. Alone, a 224x224
# frame was placed in 6-7 us in a ring of 2-8 MB, 11-14 in one of 16-32; between env steps, 25-45 us in
# rings of 1, 2 and 8 MB alike, and rings of 1-2 MB made the stepping side wait for the child
MIN_BYTES = 4096  # smaller arrays travel in the message itself
_ALIGN = 64
_CONTROL = 64  # bytes after the ring: uint64 words, the child's read position and its replies, then the
# stepping side's head and floor (its own, kept there so that the C hand-off, `packed_handoff.c`, shares them)
RELEASED, REPLIES, HEAD, FLOOR = range(4)  # the control words' indices


class RingArray(NamedTuple):
    """Where an array is in the ring: its offset, shape and dtype, and the ring position after it
    (what the child reports once it has copied the array out)."""

    offset: int
    shape: tuple
    dtype: str
    end: int

    def __reduce__(self):  # a plain tuple's pickling: 4x faster than a NamedTuple's __getnewargs__
        return RingArray, tuple(self)


class RingRows(NamedTuple):
    """An array placed row by row (a vector step's frames, N of them, say): a `RingArray` a row."""

    rows: tuple


def pieces(array: np.ndarray, capacity: int) -> list[np.ndarray]:
    """What of `array` is placed as one: the array, or its rows when it is over a quarter of the ring
    (so that a message's arrays fit beside what the child has yet to read)."""
    return list(array) if array.ndim > 1 and ring_bytes(array) * 4 > capacity else [array]


def shared_file(capacity: int) -> tuple[int, object]:
    """A file descriptor of the ring's memory, `capacity` bytes and its control words, that another
    process can map (memfd on Linux, an unlinked temporary file elsewhere), and the object that
    keeps it open."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("objnav-frames")
        keep = None
    else:
        keep = tempfile.TemporaryFile()
        fd = keep.fileno()
    os.ftruncate(fd, capacity + _CONTROL)
    return fd, keep


def child_map(fd: int, size: int) -> mmap.mmap:
    """The child's mapping of shared memory, its pages made at once where the OS can (Linux's
    MAP_POPULATE): as the child starts, on its core, not at the stepping side's first write to each
    (a 4 kB page's fault there ~4 us, a 224x224 frame on fresh pages ~150 us; a /tmp script,
    2026-12-24). The stepping side's first touch of a page is then a minor fault."""
    return mmap.mmap(fd, size, flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0))


def control_words(buffer, offset: int, n: int = 2) -> memoryview:
    """`n` aligned 8-byte words of shared memory at `offset`, each written by one process only:
    loads and stores of them are whole. A memoryview's item is a Python int (~25 ns a load against
    ~70 through a numpy array); release it before closing the map."""
    return memoryview(buffer)[offset:offset + 8 * n].cast("Q")


class RingWriter:
    """The stepping side: places arrays in the ring, in order, behind what the child has read."""

    def __init__(self, capacity: int | None = None) -> None:
        self.capacity = capacity = capacity or CAPACITY
        self.fd, self._keep = shared_file(capacity)
        self.memory = mmap.mmap(self.fd, capacity + _CONTROL)  # (the C hand-off writes it too)
        # how far the child has read, its replies sent (`released`, `replies`; read directly on a packed step's
        # path, where a property's call is ~1.3k instructions); then ring positions (bytes, ever increasing):
        # placed up to `head`, and nothing unread before the floor (where a jump to a lap's start began)
        self.control = control_words(self.memory, capacity, 4)

    @property
    def head(self) -> int:
        """Ring position up to which arrays are placed."""
        return self.control[HEAD]

    @property
    def released(self) -> int:
        """Ring position up to which the child has taken the arrays out (or nothing was placed)."""
        return max(self.control[RELEASED], self.control[FLOOR])

    @property
    def replies(self) -> int:
        """Replies the child has sent so far."""
        return self.control[REPLIES]

    def place(self, array: np.ndarray) -> RingArray | None:
        """`array` copied into the ring, or None while the child has not read far enough for it
        (or ever, for an array larger than the ring)."""
        offset = self.put(array)
        return None if offset is None else RingArray(offset, array.shape, array.dtype.str, self.control[HEAD])

    def put(self, array: np.ndarray) -> int | None:
        """`place` without its token: the array's offset (its end is `head` now), or None. A packed
        step's frames go this way (`step_log`)."""
        offset = self._room((array.nbytes + _ALIGN - 1) // _ALIGN * _ALIGN)  # (`ring_bytes`, written out)
        if offset is None:
            return None
        if array.flags.c_contiguous and array.dtype.isnative:  # the array's own buffer: 0.8 us less than numpy
            self.memory[offset:offset + array.nbytes] = array
        else:
            np.copyto(np.ndarray(array.shape, array.dtype, buffer=self.memory, offset=offset), array)
        return offset

    def place_bytes(self, data: bytes) -> RingArray | None:
        """`data` copied into the ring as `place` would a uint8 array of it (a pickled message; a
        slice assignment, ~3 us less than through numpy between env steps)."""
        n = len(data)
        offset = self._room((n + _ALIGN - 1) // _ALIGN * _ALIGN)
        if offset is None:
            return None
        self.memory[offset:offset + n] = data
        return RingArray(offset, (n,), "|u1", self.control[HEAD])

    def _room(self, size: int) -> int | None:
        """The offset of `size` bytes of the ring taken for the next array (None: not free yet)."""
        control, capacity = self.control, self.capacity
        start = control[HEAD]
        released = max(control[RELEASED], control[FLOOR])  # (`released`, written out)
        empty = start == released  # the child has taken everything out
        if start % capacity and (empty or start % capacity + size > capacity):
            # on at the next lap: never across the end, and from the start whenever the ring is
            # empty, so that the same few slots, still in cache, serve a child that keeps up
            start += capacity - start % capacity
            if empty:  # the lap's rest was skipped, not placed: nothing before `start` waits to be read
                control[FLOOR] = released = start
        if start + size - released > capacity:
            return None
        control[HEAD] = start + size
        return start % capacity

    def close(self) -> None:
        self.control.release()
        self.memory.close()
        if self._keep is None:
            os.close(self.fd)
        else:
            self._keep.close()


class RingReader:
    """The child's side: arrays copied out of the ring, and how far it has read."""

    def __init__(self, fd: int, capacity: int) -> None:
        self.memory = child_map(fd, capacity + _CONTROL)
        self._control = control_words(self.memory, capacity)

    @property
    def read_to(self) -> int:
        """Ring position up to which arrays have been taken out (the writer may reuse their room)."""
        return self._control[RELEASED]

    def replied(self) -> None:
        """Count a reply sent in the pipe (after it is written there)."""
        self._control[REPLIES] += 1

    def take(self, token: RingArray) -> np.ndarray:
        """The array `token` stands for, copied out of the ring (and its room given back)."""
        out = self._view(token).copy()
        self.release(token.end)
        return out

    def take_rows(self, token: RingRows) -> np.ndarray:
        """The array placed row by row, its rows stacked (one copy)."""
        out = np.stack([self._view(row) for row in token.rows])
        self.release(token.rows[-1].end)
        return out

    def bytes_at(self, offset: int, n: int) -> bytes:
        """`n` bytes placed at `offset` (a pickled message), copied out; their room is given back
        by `release`, once what the message stands for is out too."""
        return self.memory[offset:offset + n]

    def release(self, end: int) -> None:
        """Give back the ring up to position `end` (after what is before it was copied out)."""
        if end > self._control[RELEASED]:  # the copy is made before its room is given back
            self._control[RELEASED] = end

    def _view(self, token: RingArray) -> np.ndarray:
        count = int(np.prod(token.shape, dtype=np.int64))
        return np.frombuffer(self.memory, np.dtype(token.dtype), count, token.offset).reshape(token.shape)

    def close(self) -> None:
        self._control.release()
        self.memory.close()

    def restore(self, message: tuple | None) -> tuple | None:
        """`message` with every `RingArray` (`RingRows`) in its dicts replaced by the array it stands
        for (None, the writer's close, as it is)."""
        if message is None or not any(type(part) is dict for part in message):
            return message
        return tuple({k: self._array(v) for k, v in part.items()} if type(part) is dict else part for part in message)

    def _array(self, value):
        kind = type(value)
        return self.take(value) if kind is RingArray else self.take_rows(value) if kind is RingRows else value


def ring_bytes(array: np.ndarray) -> int:
    """The bytes `array` takes in the ring."""
    return (array.nbytes + _ALIGN - 1) // _ALIGN * _ALIGN
