"""The shared-memory ring that carries frames to the recorder's writer process: arrays come out as
they went in, in order, and nothing the reader has not taken is ever overwritten."""

import numpy as np

from objnav_data.recording.frame_ring import RingArray, RingReader, RingRows, RingWriter, pieces, ring_bytes


def pair(capacity: int) -> tuple[RingWriter, RingReader]:
    w = RingWriter(capacity)
    return w, RingReader(w.fd, capacity)


def test_arrays_come_out_as_they_went_in():
    w, r = pair(1 << 20)
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), rng.random((64, 64, 1), dtype=np.float32),
              rng.integers(0, 256, (4, 48, 48, 3), dtype=np.uint8)[:, ::2, 1:],  # not contiguous
              rng.normal(size=(32, 1)).astype(">f8"),  # another byte order
              np.array(2.5), np.zeros((0, 3), np.uint8), rng.random((5, 7)) > 0.5]  # 0-d, empty, bool
    tokens = [w.place(f) for f in frames]
    assert all(type(t) is RingArray for t in tokens)
    for f, t in zip(frames, tokens):
        out = r.take(t)
        assert out.dtype == f.dtype and out.shape == f.shape and np.array_equal(out, f)
        out[...] = 0  # a copy: the ring is the writer's to reuse
    assert r.read_to == w.head
    w.close()


def test_a_full_ring_refuses_until_read_and_never_overwrites_what_is_unread():
    w, r = pair(10_000)
    frames = [np.full(3_000, k, np.uint8) for k in range(6)]
    tokens = [w.place(f) for f in frames[:3]]
    assert w.place(frames[3]) is None  # 9,024 bytes in use of 10,000
    assert np.array_equal(r.take(tokens[0]), frames[0])
    assert w.released == r.read_to == tokens[0].end  # told through the shared control word
    t3 = w.place(frames[3])  # the tail of the ring is too short: on at the start of the next lap
    assert t3 is not None and t3.offset == 0
    assert w.place(frames[4]) is None  # frames 1 and 2 are still unread
    assert np.array_equal(r.take(tokens[1]), frames[1]) and np.array_equal(r.take(tokens[2]), frames[2])
    t4 = w.place(frames[4])
    assert t4 is not None
    assert np.array_equal(r.take(t3), frames[3]) and np.array_equal(r.take(t4), frames[4])
    assert ring_bytes(frames[0]) == 3_008  # aligned to 64 bytes
    assert w.released == w.head
    assert w.place(np.zeros(10_001, np.uint8)) is None  # larger than the ring: never
    w.close()


def test_a_message_gets_its_arrays_back():
    w, r = pair(1 << 16)
    frame = np.arange(12_288, dtype=np.uint8).reshape(64, 64, 3)
    message = ("step", "id", 3, {"rgb": w.place(frame), "goal": 2}, None, None, {"log_prob": -0.5})
    out = r.restore(message)
    assert out[:3] == ("step", "id", 3) and out[3]["goal"] == 2 and np.array_equal(out[3]["rgb"], frame)
    assert out[6] == {"log_prob": -0.5}
    assert r.restore(("sync",)) == ("sync",)
    w.close()


def test_an_array_over_a_quarter_of_the_ring_goes_row_by_row():
    w, r = pair(100_000)
    batch = np.arange(4 * 64 * 64 * 3, dtype=np.uint8).reshape(4, 64, 64, 3)  # 49 kB: four rows of 12 kB
    rows = pieces(batch, w.capacity)
    first = batch[0]
    assert len(rows) == 4 and pieces(first, w.capacity)[0] is first
    token = RingRows(tuple(w.place(row) for row in rows))
    out = r.restore(("step_all", ["a", "b", "c", "d"], None, {"rgb": token}))[3]["rgb"]
    assert out.shape == batch.shape and np.array_equal(out, batch) and r.read_to == w.head
    w.close()


def test_the_readers_replies_are_counted_where_the_writer_sees_them():
    w, r = pair(4096)
    assert w.replies == 0
    r.replied()
    r.replied()
    assert w.replies == 2
    other = RingReader(w.fd, 4096)  # another mapping of the same memory: what the child has
    other.replied()
    assert w.replies == 3
    other.close()
    r.close()
    w.close()


def test_an_empty_ring_starts_again_at_its_start():
    w, r = pair(10_000)
    frames = [np.full(3_000, k, np.uint8) for k in range(4)]
    t0 = w.place(frames[0])
    assert np.array_equal(r.take(t0), frames[0])
    t1 = w.place(frames[1])  # everything was read: back at the start, where the cache still has the ring
    assert t1.offset == 0 and t1.end > t0.end
    t2 = w.place(frames[2])
    assert t2.offset == 3_008  # something unread: on behind it
    assert np.array_equal(r.take(t1), frames[1]) and np.array_equal(r.take(t2), frames[2])
    t3 = w.place(frames[3])
    assert t3.offset == 0 and np.array_equal(r.take(t3), frames[3])
    w.close()
