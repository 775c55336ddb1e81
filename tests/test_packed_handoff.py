"""The writer process's packed hand-off in C (`packed_handoff.c`): the same bytes in the frame ring
and the step log as the Python path (`RingWriter.put`, `LogWriter.step` and `.begin`) writes, over
laps of a small ring and a child reading behind; and every step it does not pack left untouched
for the Python path."""

import dataclasses
import platform
import struct

import numpy as np
import pytest

from objnav_data.env.records import StepRecord
from objnav_data.env.rewards import BREAKDOWN_KEYS
from objnav_data.recording import frame_ring, step_log, writer_process
from objnav_data.recording.frame_ring import RingReader, RingWriter
from objnav_data.recording.step_log import STEP, LogReader, LogWriter

HANDOFF = writer_process.HANDOFF
X86_64 = platform.machine().lower() in ("x86_64", "amd64")
needs_c = pytest.mark.skipif(HANDOFF is None, reason="the C hand-off is built on x86-64 only")
SHAPE = (64, 64, 3)
SPEC = (SHAPE, "B")  # `writer_process.handoff_spec` of an rgb-only uint8 episode


def test_built_on_x86_64_with_the_layout_of_the_python_path():
    """`make install` builds it here (x86-64, gcc): a silent failure of the optional build would
    leave every recording on the slower path."""
    if not X86_64:
        assert HANDOFF is None
        return
    assert HANDOFF is not None, "objnav_data/recording/packed_handoff.c was not built: pip install -e . again"
    assert (HANDOFF.SLOTS, HANDOFF.SLOT_BYTES, HANDOFF.STEP_BYTES, HANDOFF.ALIGN) == (
        step_log.SLOTS, step_log.SLOT_BYTES, STEP.size, frame_ring._ALIGN)
    assert writer_process.handoff_spec(step_log.frames_like({"rgb": (SHAPE, "|u1")})) == SPEC
    assert writer_process.handoff_spec(step_log.frames_like({"rgb": (SHAPE, "|u1"), "depth": ((64, 64, 1), "<f4")})) \
        is None


def record(rng: np.random.Generator, k: int, **change) -> StepRecord:
    """A StepRecord of random values, some of them numpy numbers (as a dataset's or a reward's)."""
    num = (lambda x: np.float64(x)) if k % 3 == 0 else float
    rec = StepRecord(step=k, position=(num(rng.normal()), float(rng.normal()), float(rng.normal())),
                     rotation=num(rng.uniform(0, 360)), horizon=float(rng.choice([0, 30, -30])),
                     last_action_success=bool(rng.random() < 0.5), target_visible=np.bool_(rng.random() < 0.3),
                     target_seen=bool(rng.random() < 0.5), cell=int(rng.integers(0, 900)),
                     cell_visits=np.int64(rng.integers(1, 5)) if k % 2 else int(rng.integers(1, 5)),
                     cells_visited=int(rng.integers(1, 50)), n_grid=900, path_length=float(rng.uniform(0, 20)),
                     geodesic_distance=None if k % 4 == 0 else float(rng.uniform(0, 9)), reward=float(rng.normal()),
                     reward_breakdown={key: float(rng.normal()) for key in BREAKDOWN_KEYS}, intrinsic_inputs=None)
    return dataclasses.replace(rec, **change)


class Side:
    """A ring and a log as the stepping side has them, and a child's readers of both."""

    def __init__(self, capacity: int) -> None:
        self.ring, self.log = RingWriter(capacity), LogWriter()
        self.ring_reader, self.log_reader = RingReader(self.ring.fd, capacity), LogReader(self.log.fd)

    def read(self, n: int) -> None:
        """The child takes `n` messages in (the frames they point at released with them)."""
        for _ in range(min(n, self.log.head - self.log_reader.tail)):
            kind = self.log_reader.kind()
            values = self.log_reader.step()[0] if kind == step_log.K_STEP else self.log_reader.begin()
            end = values[5] if kind == step_log.K_STEP else values[8]
            self.ring_reader.release(end)
            self.log_reader.read()

    def state(self) -> tuple:
        return bytes(self.ring.memory), bytes(self.log.memory)

    def close(self) -> None:
        for part in (self.ring_reader, self.log_reader, self.ring, self.log):
            part.close()


def python_step(side: Side, number: int, action: int, obs: dict, rec, tail: bytes) -> bool:
    """What the Python path writes for a packed step (False, as C's, with no room: nothing done)."""
    if side.log.full:
        return False
    at = side.ring.put(obs["rgb"])
    if at is None:
        return False
    assert side.log.step(number, action, obs["goal"], (at, side.ring.head, 0, 0), rec, tail)
    return True


def python_begin(side: Side, number: int, obs: dict, fields: bytes) -> bool:
    """What the Python path writes for a packed begin: its frame, then its fields, then its slot."""
    ring = side.ring
    if side.log.full:
        return False
    saved = ring.control[frame_ring.HEAD], ring.control[frame_ring.FLOOR]
    fits = ring._room(frame_ring.ring_bytes(obs["rgb"])) is not None and \
        ring._room(frame_ring.ring_bytes(np.frombuffer(fields, np.uint8))) is not None
    ring.control[frame_ring.HEAD], ring.control[frame_ring.FLOOR] = saved
    if not fits:  # C takes room for both or for neither
        return False
    at = ring.put(obs["rgb"])
    frame_end = ring.head
    assert side.log.begin(number, (at, frame_end, 0, 0), ring.place_bytes(fields))
    return True


@needs_c
def test_the_same_bytes_as_the_python_path_over_laps_of_the_ring():
    """Begins and steps of 64x64 frames (12 kB) through a 50 kB ring, the child 0-5 messages behind:
    after every call both sides' ring, log and control words are equal byte for byte, and each
    call that found no room (the ring or the log full) did nothing on either side."""
    rng = np.random.default_rng(0)
    c_side, py_side = Side(50_000), Side(50_000)
    done = refused = 0
    for k in range(400):
        obs = {"rgb": rng.integers(0, 256, SHAPE, dtype=np.uint8), "goal": int(rng.integers(0, 12))}
        if k % 7 == 0:
            fields = bytes(rng.integers(0, 256, int(rng.integers(100, 900)), dtype=np.uint8))
            ok = HANDOFF.begin(c_side.ring.memory, c_side.log.memory, k, obs, record(rng, 0), fields, *SPEC)
            assert ok == python_begin(py_side, k, obs, fields)
        else:
            tail = b"" if k % 5 else step_log.end_fields(
                step_log.EpisodeEnd(True, 0.5, 3.2, "easy", k % 500, 1.25, "stop"))
            rec, action = record(rng, k), int(rng.integers(-1, 6))
            ok = HANDOFF.step(c_side.ring.memory, c_side.log.memory, k, action, obs, rec, tail, *SPEC)
            assert ok == python_step(py_side, k, action, obs, rec, tail)
        done, refused = done + ok, refused + (not ok)
        assert c_side.state() == py_side.state(), k
        behind = int(rng.integers(0, 3))
        c_side.read(behind)
        py_side.read(behind)
    assert done > 200 and refused > 20  # both the common case and the full ring were met
    assert c_side.ring.head > 20 * 50_000  # ... over many laps
    c_side.close()
    py_side.close()


@needs_c
def test_the_log_full_refused_with_nothing_done():
    side = Side(1 << 20)
    rng = np.random.default_rng(1)
    obs = {"rgb": np.zeros(SHAPE, np.uint8), "goal": 3}
    rec = record(rng, 1)
    for _ in range(step_log.SLOTS):
        side.log.pickled(frame_ring.RingArray(0, (0,), "|u1", 0))
    before = side.state()
    assert not HANDOFF.step(side.ring.memory, side.log.memory, 1, 0, obs, rec, b"", *SPEC)
    assert not HANDOFF.begin(side.ring.memory, side.log.memory, 1, obs, rec, b"fields", *SPEC)
    assert side.state() == before
    side.log_reader.read()
    assert HANDOFF.step(side.ring.memory, side.log.memory, 1, 0, obs, rec, b"", *SPEC)
    side.close()


REFUSED_AT_BEGIN = ("depth", "goal numpy", "goal missing", "rgb not contiguous", "rgb shape", "rgb dtype",
                    "rgb subclass", "rgb a list", "obs not a dict", "intrinsic inputs", "breakdown short",
                    "episode negative")


@needs_c
@pytest.mark.parametrize("case", ["depth", "goal numpy", "goal missing", "rgb not contiguous", "rgb shape", "rgb dtype",
                                  "rgb subclass", "rgb a list", "obs not a dict", "intrinsic inputs", "breakdown key",
                                  "breakdown short", "cell a float", "cell too large", "position a list",
                                  "position short", "rotation None", "action too large", "episode negative",
                                  "tail too long", "tail not bytes"])
def test_what_it_does_not_pack_it_leaves_to_the_python_path(case):
    """False and nothing written, for the Python path to wait, pickle or raise as `struct` does."""
    rng = np.random.default_rng(2)
    rgb = rng.integers(0, 256, SHAPE, dtype=np.uint8)
    obs, rec, args = {"rgb": rgb, "goal": 4}, record(rng, 1), {"episode": 1, "action": 2, "tail": b""}
    changes = {
        "depth": lambda: obs.update(depth=np.zeros((64, 64, 1), np.float32)),
        "goal numpy": lambda: obs.update(goal=np.int64(4)),
        "goal missing": lambda: (obs.pop("goal"), obs.update(other=1)),
        "rgb not contiguous": lambda: obs.update(rgb=np.zeros((64, 128, 3), np.uint8)[:, ::2]),
        "rgb shape": lambda: obs.update(rgb=np.zeros((64, 63, 3), np.uint8)),
        "rgb dtype": lambda: obs.update(rgb=rgb.astype(np.int8)),
        "rgb subclass": lambda: obs.update(rgb=rgb.view(type("Frame", (np.ndarray,), {}))),
        "rgb a list": lambda: obs.update(rgb=rgb.tolist()),
        "intrinsic inputs": lambda: setattr(rec, "intrinsic_inputs", {"gate": 1.0}),
        "breakdown key": lambda: setattr(rec, "reward_breakdown", {**{k: 0.0 for k in BREAKDOWN_KEYS[1:]}, "x": 0.0}),
        "breakdown short": lambda: setattr(rec, "reward_breakdown", {k: 0.0 for k in BREAKDOWN_KEYS[1:]}),
        "cell a float": lambda: setattr(rec, "cell", 1.5),
        "cell too large": lambda: setattr(rec, "cell", 2 ** 31),
        "position a list": lambda: setattr(rec, "position", [0.0, 0.0, 0.0]),
        "position short": lambda: setattr(rec, "position", (0.0, 0.0)),
        "rotation None": lambda: setattr(rec, "rotation", None),
        "action too large": lambda: args.update(action=2 ** 31),
        "episode negative": lambda: args.update(episode=-1),
        "tail too long": lambda: args.update(tail=b"x" * (step_log.END_BYTES + 1)),
        "tail not bytes": lambda: args.update(tail=bytearray(b"")),
        "obs not a dict": lambda: None,  # (below)
    }
    changes[case]()
    the_obs = obs if case != "obs not a dict" else list(obs.items())
    side = Side(1 << 20)
    before = side.state()
    assert not HANDOFF.step(side.ring.memory, side.log.memory, args["episode"], args["action"], the_obs, rec,
                            args["tail"], *SPEC)
    if case in REFUSED_AT_BEGIN:  # (a begin's record goes in its pickled fields)
        assert not HANDOFF.begin(side.ring.memory, side.log.memory, args["episode"], the_obs, rec, b"f", *SPEC)
    assert side.state() == before
    if case in ("cell a float", "cell too large", "rotation None", "action too large", "episode negative"):
        with pytest.raises(struct.error):  # what the Python path then raises
            python_step(side, args["episode"], args["action"], obs, rec, args["tail"])
    side.close()
