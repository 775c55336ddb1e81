"""Large arrays (frames) handed to the recorder's writer process through shared memory, not the pipe.

Pickled into the pipe, a 224x224 frame cost the stepping process ~220 us (a fresh 150 kB buffer
each time) and the pipe, a few frames deep, kept both processes waiting on each other. Here the
stepping side copies each large array into a ring of shared memory that the child maps as well
(6-7 us a 224x224 frame) and the message carries a `RingArray` in its place. The child copies the array
out as it takes the message and reports how far it has read, so the stepping side never
overwrites what the child has not taken yet; when the ring is full it waits for the child.
"""

from __future__ import annotations

import mmap
import os
import tempfile
from typing import NamedTuple

import numpy as np

CAPACITY = 8 << 20  # bytes: ~55 224x224 frames, ~20 vector steps of 32 64x64 frames; small enough to
# stay in cache: a 224x224 frame is placed in 6-7 us in a ring of 2-8 MB, 11-14 in one of 16-32
MIN_BYTES = 4096  # smaller arrays travel in the message itself
_ALIGN = 64


class RingArray(NamedTuple):
    """Where an array is in the ring: its offset, shape and dtype, and the ring position after it
    (what the child reports once it has copied the array out)."""

    offset: int
    shape: tuple
    dtype: str
    end: int


class RingRows(NamedTuple):
    """An array placed row by row (a vector step's frames, N of them, say): a `RingArray` a row."""

    rows: tuple


def pieces(array: np.ndarray, capacity: int) -> list[np.ndarray]:
    """What of `array` is placed as one: the array, or its rows when it is over a quarter of the ring
    (so that a message's arrays fit beside what the child has yet to read)."""
    return list(array) if array.ndim > 1 and ring_bytes(array) * 4 > capacity else [array]


def shared_file(capacity: int) -> tuple[int, object]:
    """A file descriptor of `capacity` bytes of memory another process can map (memfd on Linux,
    an unlinked temporary file elsewhere), and the object that keeps it open."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("objnav-frames")
        keep = None
    else:
        keep = tempfile.TemporaryFile()
        fd = keep.fileno()
    os.ftruncate(fd, capacity)
    return fd, keep


class RingWriter:
    """The stepping side: places arrays in the ring, in order, behind what the child has read."""

    def __init__(self, capacity: int | None = None) -> None:
        self.capacity = capacity = capacity or CAPACITY
        self.fd, self._keep = shared_file(capacity)
        self._map = mmap.mmap(self.fd, capacity)
        self.head = 0  # ring positions (bytes, ever increasing): placed up to here
        self.released = 0  # ... and taken by the child up to here

    def place(self, array: np.ndarray) -> RingArray | None:
        """`array` copied into the ring, or None while the child has not read far enough for it
        (or ever, for an array larger than the ring)."""
        size = ring_bytes(array)
        start = self.head
        if start % self.capacity + size > self.capacity:  # never across the end: on at the next lap
            start += self.capacity - start % self.capacity
        if start + size - self.released > self.capacity:
            return None
        offset = start % self.capacity
        np.copyto(np.ndarray(array.shape, array.dtype, buffer=self._map, offset=offset), array)
        self.head = start + size
        return RingArray(offset, array.shape, array.dtype.str, self.head)

    def close(self) -> None:
        self._map.close()
        if self._keep is None:
            os.close(self.fd)
        else:
            self._keep.close()


class RingReader:
    """The child's side: arrays copied out of the ring, and how far it has read."""

    def __init__(self, fd: int, capacity: int) -> None:
        self._map = mmap.mmap(fd, capacity, prot=mmap.PROT_READ)
        self.read_to = 0

    def take(self, token: RingArray) -> np.ndarray:
        """The array `token` stands for, copied out of the ring."""
        self.read_to = max(self.read_to, token.end)
        return self._view(token).copy()

    def take_rows(self, token: RingRows) -> np.ndarray:
        """The array placed row by row, its rows stacked (one copy)."""
        self.read_to = max(self.read_to, token.rows[-1].end)
        return np.stack([self._view(row) for row in token.rows])

    def _view(self, token: RingArray) -> np.ndarray:
        count = int(np.prod(token.shape, dtype=np.int64))
        return np.frombuffer(self._map, np.dtype(token.dtype), count, token.offset).reshape(token.shape)

    def restore(self, message: tuple) -> tuple:
        """`message` with every `RingArray` (`RingRows`) in its dicts replaced by the array it stands for."""
        if not any(type(part) is dict for part in message):
            return message
        return tuple({k: self._array(v) for k, v in part.items()} if type(part) is dict else part for part in message)

    def _array(self, value):
        kind = type(value)
        return self.take(value) if kind is RingArray else self.take_rows(value) if kind is RingRows else value


def ring_bytes(array: np.ndarray) -> int:
    """The bytes `array` takes in the ring."""
    return (array.nbytes + _ALIGN - 1) // _ALIGN * _ALIGN
