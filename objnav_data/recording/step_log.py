"""The writer process's messages in shared memory (`writer_process`, `writer_child`): a log of
fixed slots that the stepping side fills in order and the child reads in order, with no syscall on
either side. A single env's step is packed into its slot (`struct`, ~2 us, against ~6 us pickled
into a pipe with its share of the pipe's writes and replies), an episode's end with it (its
`EpisodeEnd`'s fields after the step); an episode's begin is a slot that points at its frames and
at its fields in the frame ring. Those fields are pickled as tuples of plain values: between env
steps, 12 us for a begin's against 45 for the records themselves, whose dataclass reducers run
Python (marshal was no faster, and writes a numpy number as bytes without a word). Any other
message is pickled into the frame ring and its slot says where; one too large for the ring goes
down the pipe, and its slot says to read it there. Each side writes one control word: the
stepping side the head (slots published), the child the tail (slots read).

A message is the child's once its slot is published: the head is stored after the slot's bytes
(and the frames' before them), and on x86-64 other cores see stores in that order. Elsewhere
(`ORDERED` false) every message goes down the pipe, whose syscalls order them, and the slots only
count. `packed_handoff.c` writes a packed step's and begin's slots as `LogWriter` does, in C, and
publishes them through the same head. Measured (bench/README.md, 2026-12-24; 200 random-policy
episodes at 224x224, 6 pairs alternated): a prototype +14.9% over the bare loop against the pipe's
+26.9%; the commit +17.9% against the writer thread's +30.1%."""

from __future__ import annotations

import math
import mmap
import operator
import pickle
import platform
import struct

import numpy as np

from objnav_data.dataset.episodes import Episode
from objnav_data.dataset.task import DIFFICULTIES
from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord, TargetObject
from objnav_data.env.rewards import BREAKDOWN_KEYS
from objnav_data.recording.frame_ring import child_map, control_words, ring_bytes, shared_file

SLOTS = 4096  # messages the child may be behind by (the frame ring, ~55 224x224 frames, fills first)
SLOT_BYTES = 256
ORDERED = platform.machine().lower() in ("x86_64", "amd64")  # stores seen in program order (TSO)
K_STEP, K_PICKLED, K_PIPE, K_BEGIN = 1, 2, 3, 4
_BREAKDOWN = operator.itemgetter(*BREAKDOWN_KEYS)  # a StepRecord's reward_breakdown, in STEP's order
_N_BREAKDOWN = len(BREAKDOWN_KEYS)
# kind, episode, action, goal, rgb (offset, end), depth (offset, end; end 0: none), then the StepRecord:
# step, position, rotation, horizon, last_action_success, target_visible, target_seen, cell, cell_visits,
# cells_visited, n_grid, path_length, geodesic_distance (NaN: None), reward, reward_breakdown; then the
# bytes of the episode's end that follow in the slot (0: not its end)
STEP = struct.Struct("<BIiqQQQQi3ddd???iiiiddd6dB")
END_BYTES = SLOT_BYTES - STEP.size  # room for an EpisodeEnd's `end_fields`
# 0, then an EpisodeEnd's success, spl, shortest_path_length (NaN: None), difficulty (an index into
# _DIFFICULTIES), episode_length, return_total, ended_by (an index into _ENDED_BY)
END = struct.Struct("<B?ddBqdB")
_DIFFICULTIES = (None, *DIFFICULTIES)  # None: an episode without one (the test split)
_ENDED_BY = ("stop", "max_steps")
_DIFFICULTY_CODE = {name: i for i, name in enumerate(_DIFFICULTIES)}
_ENDED_BY_CODE = {name: i for i, name in enumerate(_ENDED_BY)}
PICKLED = struct.Struct("<BQQQ")  # kind, offset in the frame ring, bytes, ring position after them
# kind, episode, rgb (offset, end), depth (offset, end; end 0: none), its fields (offset in the ring,
# bytes, ring position after them)
BEGIN = struct.Struct("<BIQQQQQQQ")
_EPISODE = operator.attrgetter(*Episode.__slots__)
_RECORD = operator.attrgetter(*StepRecord.__slots__)
_END = operator.attrgetter(*EpisodeEnd.__slots__)


class _Log:
    def __init__(self, fd: int | None = None) -> None:
        if fd is None:
            self.fd, self._keep = shared_file(SLOTS * SLOT_BYTES)
            self.memory = mmap.mmap(self.fd, SLOTS * SLOT_BYTES + 64)
        else:  # the child's
            self.fd, self._keep = fd, None
            self.memory = child_map(self.fd, SLOTS * SLOT_BYTES + 64)
        self._control = control_words(self.memory, SLOTS * SLOT_BYTES)  # head, tail

    def close(self) -> None:
        self._control.release()
        self.memory.close()
        if self._keep is not None:
            self._keep.close()


class LogWriter(_Log):
    """The stepping side: slots filled and published in order."""

    @property
    def head(self) -> int:
        """Slots published (this side's control word: the C hand-off, `packed_handoff.c`, publishes too)."""
        return self._control[0]

    @property
    def full(self) -> bool:
        return self._control[0] - self._control[1] >= SLOTS

    def step(self, episode: int, action: int, goal: int, frames: tuple[int, int, int, int], rec,
             end: bytes = b"") -> bool:
        """A step of one episode: where its frames are in the ring (rgb's offset and end, depth's; an
        end of 0: no depth) and its `StepRecord` packed into a slot, and at its end the
        `end_fields` of its EpisodeEnd. False, and nothing done, while the log is full (`full`,
        written out, as is `_publish`: the packed step's path)."""
        control = self._control
        head = control[0]
        if head - control[1] >= SLOTS:
            return False
        x, y, z = rec.position
        g, b = rec.geodesic_distance, rec.reward_breakdown
        at = head % SLOTS * SLOT_BYTES
        STEP.pack_into(self.memory, at, K_STEP, episode, action, goal, *frames, rec.step,
                       x, y, z, rec.rotation, rec.horizon, rec.last_action_success, rec.target_visible,
                       rec.target_seen, rec.cell, rec.cell_visits, rec.cells_visited, rec.n_grid, rec.path_length,
                       math.nan if g is None else g, rec.reward, *_BREAKDOWN(b), len(end))
        if end:
            self.memory[at + STEP.size:at + STEP.size + len(end)] = end
        control[0] = head + 1  # after the slot's bytes
        return True

    def begin(self, episode: int, frames: tuple[int, int, int, int], fields) -> bool:
        """An episode's begin: where its first frames are in the ring (as a step's) and the ring
        token of its `begin_fields`. Like every message here, False and nothing done while the log
        is full."""
        if self.full:
            return False
        BEGIN.pack_into(self.memory, self._control[0] % SLOTS * SLOT_BYTES, K_BEGIN, episode, *frames,
                        fields.offset, fields.shape[0], fields.end)
        self._publish()
        return True

    def pickled(self, token) -> bool:
        """A pickled message, placed in the frame ring (`token`: its `RingArray`)."""
        if self.full:
            return False
        PICKLED.pack_into(self.memory, self._control[0] % SLOTS * SLOT_BYTES, K_PICKLED, token.offset, token.shape[0],
                          token.end)
        self._publish()
        return True

    def piped(self) -> bool:
        """A message about to go down the pipe: the child reads it there, in its turn."""
        if self.full:
            return False
        self.memory[self._control[0] % SLOTS * SLOT_BYTES] = K_PIPE
        self._publish()
        return True

    def _publish(self) -> None:
        self._control[0] += 1  # after the slot's bytes


class LogReader(_Log):
    """The child's side: the slots published, in order."""

    def __init__(self, fd: int) -> None:
        super().__init__(fd)
        self.tail = 0

    @property
    def published(self) -> int:
        return self._control[0]

    def kind(self) -> int:
        return self.memory[self.tail % SLOTS * SLOT_BYTES] if ORDERED else K_PIPE

    def step(self) -> tuple[tuple, bytes]:
        """The packed step's values (STEP's, but the last) and its end's bytes (b"": none)."""
        at = self.tail % SLOTS * SLOT_BYTES
        values = STEP.unpack_from(self.memory, at)
        n = values[-1]
        return values[:-1], self.memory[at + STEP.size:at + STEP.size + n] if n else b""

    def begin(self) -> tuple:
        return BEGIN.unpack_from(self.memory, self.tail % SLOTS * SLOT_BYTES)

    def pickled(self) -> tuple[int, int, int]:
        return PICKLED.unpack_from(self.memory, self.tail % SLOTS * SLOT_BYTES)[1:]

    def read(self) -> None:
        """The slot at the tail is done with: the stepping side may fill it again."""
        self.tail += 1
        self._control[1] = self.tail


def packable(obs: dict, rec, like: tuple | None) -> bool:
    """Whether a step goes packed: its episode's frames packable and as at its start (`like`:
    `frames_like` of its `packed_frames`), an int goal, the records' usual fields (no RND inputs)."""
    if (like is None or rec.intrinsic_inputs is not None or type(obs.get("goal")) is not int
            or len(obs) != len(like) + 1 or len(rec.reward_breakdown) != _N_BREAKDOWN):
        return False
    for k, shape, dtype in like:
        v = obs.get(k)
        if type(v) is not np.ndarray or v.shape != shape or v.dtype != dtype:
            return False
    return True


def frames_like(shapes: dict | None) -> tuple | None:
    """`packed_frames` as `packable` checks a step's frames against them: (key, shape, np.dtype)
    with rgb first (a dtype's comparison, not its `.str`, which makes a string each time)."""
    return None if shapes is None else tuple((k, shape, np.dtype(dtype)) for k, (shape, dtype) in sorted(
        shapes.items(), key=lambda item: item[0] != "rgb"))


def frame_shapes(obs: dict) -> dict:
    """The shapes and dtypes of an episode's frames (rgb, depth), from its first observation."""
    return {k: (v.shape, v.dtype.str) for k, v in obs.items() if k in ("rgb", "depth") and type(v) is np.ndarray}


def packed_frames(obs: dict, capacity: int) -> dict | None:
    """An episode's `frame_shapes` if its steps can go packed, decided once at its start: on a CPU
    whose stores other cores see in order, an rgb frame, each frame within a quarter of the ring
    (`capacity`); else None."""
    shapes = frame_shapes(obs)
    fits = all(ring_bytes(obs[k]) * 4 <= capacity for k in shapes)
    return shapes if ORDERED and "rgb" in shapes and fits else None


def begin_fields(record_id: str, start: EpisodeStart, grid: int, config: int, shapes: int, goal: int,
                 first: StepRecord, policy: str, seed: int) -> bytes:
    """An episode's begin but its frames, as a tuple of plain values pickled (its grid, config and
    `packed_frames` as the keys they were sent under: the shapes' dict took 2.1k of its 38.4k
    instructions, callgrind)."""
    return pickle.dumps((record_id, _EPISODE(start.episode), start.difficulty, start.start_horizon, start.noise_seed,
                         tuple((t.object_id, t.object_type, t.position) for t in start.targets), grid, config, shapes,
                         goal, _RECORD(first), policy, seed), protocol=pickle.HIGHEST_PROTOCOL)


def read_begin(fields: bytes) -> tuple:
    """`begin_fields` back as (record id, EpisodeStart with the keys of its grid and config in
    their place, its frame shapes' key, goal, first StepRecord, policy, seed)."""
    record_id, episode, difficulty, horizon, noise_seed, targets, grid, config, shapes, goal, first, policy, seed = \
        pickle.loads(fields)
    start = EpisodeStart(episode=Episode(*episode), difficulty=difficulty, start_horizon=horizon, noise_seed=noise_seed,
                         grid=grid, targets=tuple(TargetObject(*t) for t in targets), config=config)
    return record_id, start, shapes, goal, StepRecord(*first), policy, seed


def end_fields(end: EpisodeEnd) -> bytes | None:
    """An EpisodeEnd's fields for its step's slot, None when they do not fit: packed (`END`) when
    its strings are the env's (0.18 us in a loop against a pickle's 0.44), else pickled."""
    length, difficulty, ended_by = end.shortest_path_length, end.difficulty, end.ended_by
    if difficulty in _DIFFICULTY_CODE and ended_by in _ENDED_BY_CODE and (length is None or length == length):
        return END.pack(0, end.success, end.spl, math.nan if length is None else length,
                        _DIFFICULTY_CODE[difficulty], end.episode_length, end.return_total, _ENDED_BY_CODE[ended_by])
    data = pickle.dumps(_END(end), protocol=pickle.HIGHEST_PROTOCOL)  # its first byte a PROTO opcode, never 0
    return data if len(data) <= END_BYTES else None


def read_end(data: bytes) -> EpisodeEnd:
    if data[0] == 0:
        _, success, spl, length, difficulty, steps, total, ended_by = END.unpack(data)
        return EpisodeEnd(success, spl, None if math.isnan(length) else length, _DIFFICULTIES[difficulty], steps,
                          total, _ENDED_BY[ended_by])
    return EpisodeEnd(*pickle.loads(data))
