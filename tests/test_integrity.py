"""Recording integrity: CRCs written and checked against the `mcap` library's readers, a flipped
byte in each record kind found on every read path with its offset, a damaged middle told apart
from a cut end, repair salvaging both sides, one bad file never sinking the rest."""

import json
import os
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from objnav_data.cli.main import main as data_main
from objnav_data.cli.record import main as record_main
from objnav_data.recording.crc import crc32, crc32_combine
from objnav_data.recording.mcap_scan import RECORD_NAMES
from objnav_data.recording.reader import Recording, RecordingError, build_index, read_episode
from objnav_data.recording.repair import file_state, verify
from objnav_train.replay import ReplayStream, load_sequence
from system_tools import WEB, needs, node_package
from viewers.cli import main as view_main


def record(out: Path, compression: str = "none", episodes: int = 3, writer: str = "thread") -> Path:
    assert record_main(["--out", str(out), "--episodes", str(episodes), "--size", "32", "--policy", "expert",
                        "--split", "val", "--compression", compression, "--flush-every", "4",
                        "--writer", writer]) == 0
    return out


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrity")
    return {c: record(root / c, c) for c in ("none", "zstd", "lz4")}


def top_records(data: bytes) -> list[tuple[str, int, int]]:
    """(kind, offset, size) of every top-level record, by walking the file with the spec's layout."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        size = 9 + struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((RECORD_NAMES[data[pos]], pos, size))
        pos += size
    return out


def longest(directory: Path) -> Path:
    return max((directory / "episodes").glob("*.mcap"), key=lambda p: p.stat().st_size)


def copy_recording(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_the_crc_is_zlibs_and_combines_as_it():
    """MCAP's CRC is zlib's CRC-32: the faster library's must agree, continued and combined alike."""
    rng = np.random.default_rng(0)
    for n in (0, 1, 3, 64, 4097, 150_528):
        a, b = rng.bytes(int(rng.integers(0, 100))), rng.bytes(n)
        assert crc32(b) == zlib.crc32(b) and crc32(b, 12345) == zlib.crc32(b, 12345)
        assert crc32(memoryview(b)[1:]) == zlib.crc32(b[1:])
        assert crc32_combine(crc32(a), crc32(b), len(b)) == zlib.crc32(a + b)


@pytest.mark.parametrize("compression", ["", "zstd", "lz4"])
def test_messages_of_small_and_large_parts_read_back_whole_through_the_mcap_library(tmp_path, compression):
    """Messages handed over as parts (a frame's view among small fields, as the recorder's) read back
    byte for byte through the mcap library, CRCs checked, over chunks of several sizes, the writing
    thread's compressor reused from one file to the next."""
    from objnav_data.recording.mcap_write import McapWriter

    LARGE = 4096

    rng = np.random.default_rng(0)
    sent = []
    for k in range(2):  # two files in one thread: the second reuses the first's buffer and compressor
        path = tmp_path / f"{k}.mcap"
        with open(path, "wb", buffering=0) as f:
            w = McapWriter(f, compression=compression)
            channel = w.register_channel("/t", "raw", w.register_schema("s", "raw", b""))
            messages = []
            for i in range(12):
                large = rng.integers(0, 256, LARGE + 1000 * i, dtype=np.uint8)
                parts = (bytes([i]) * 7, memoryview(large), b"tail" * i, memoryview(large[: LARGE - 1]))
                w.add_message(channel, i, parts, i, i)
                messages.append(b"".join(bytes(p) for p in parts))
                if i % (3 + k) == 2:
                    w.flush()
            w.finish()
        sent.append(messages)
        with open(path, "rb") as f:
            got = [m.data for _, _, m in make_reader(f, validate_crcs=True).iter_messages()]
        assert got == messages
        with open(path, "rb") as f:
            assert sum(type(r).__name__ == "Message" for r in StreamReader(f, validate_crcs=True).records) == 12
    assert sent[0] != sent[1]


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_crcs_written_and_valid_for_the_mcap_library(recordings, compression):
    for path in (recordings[compression] / "episodes").glob("*.mcap"):
        with open(path, "rb") as f:  # stream reader: chunk CRCs and the data section CRC validated
            records = list(StreamReader(f, validate_crcs=True).records)
        with open(path, "rb") as f:
            raw = list(StreamReader(f, emit_chunks=True).records)
        chunks = [r for r in raw if type(r).__name__ == "Chunk"]
        data_end = next(r for r in raw if type(r).__name__ == "DataEnd")
        assert chunks and all(c.uncompressed_crc != 0 for c in chunks) and data_end.data_section_crc != 0
        assert {c.compression for c in chunks} == {"" if compression == "none" else compression}
        # schemas and channels inside the chunks, as the mcap library's writer puts them (compressed
        # with the messages); at the top level only their copies in the summary section
        for kind in ("Schema", "Channel"):
            top = sum(type(r).__name__ == kind for r in raw)
            assert top > 0 and sum(type(r).__name__ == kind for r in records) == 2 * top
        with open(path, "rb") as f:  # seeking reader, chunk CRCs validated
            n = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
        assert n == sum(1 for r in records if type(r).__name__ == "Message") > 0
        ep = read_episode(path)
        assert ep.integrity == "complete" and not ep.problems and ep.summary is not None


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_typescript_readers_and_foxglove_decoding_read_what_the_reader_reads(recordings, compression):
    """The mcap library's TypeScript readers (stream and indexed, CRCs validated) and Foxglove's way
    of decoding protobuf channels (protobufjs types built from each file's own schemas,
    @mcap/support; tests/web/mcap_decode.mjs) read every episode file as the project's reader does:
    every record, the frames' size and encoding, the poses, the steps, the floor grid, the header
    and the summary."""
    needs(node_package("@mcap/support"), "the mcap library's TypeScript readers (npm install in tests/web)")
    files = sorted((recordings[compression] / "episodes").glob("*.mcap"))
    run = subprocess.run(["node", str(WEB / "mcap_decode.mjs"), *map(str, files)], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    decoded = json.loads(run.stdout)
    assert [d["path"] for d in decoded] == [str(f) for f in files] and len(files) == 3
    for d, path in zip(decoded, files):
        ep, topics = read_episode(path), d["topics"]
        n, (h, w) = len(ep.steps["step"]), ep.frames.shape[1:3]
        assert d["records"]["Footer"] == d["records"]["DataEnd"] == 1
        assert d["records"]["Message"] == sum(len(t["messages"]) for t in topics.values())
        rgb = topics["/camera/rgb"]
        assert rgb["schema"] == "foxglove.RawImage" and len(rgb["messages"]) == n
        assert {(m["width"], m["height"], m["encoding"], m["step"], m["data"]) for m in rgb["messages"]} == \
            {(w, h, "rgb8", 3 * w, 3 * w * h)}
        poses = topics["/agent/pose"]
        assert poses["schema"] == "foxglove.PoseInFrame" and {m["frame_id"] for m in poses["messages"]} == {"world"}
        xyz = np.array([[m["pose"]["position"][k] for k in "xyz"] for m in poses["messages"]])
        assert np.allclose(xyz, np.c_[ep.steps["x"], ep.steps["y"], ep.steps["z"]])
        steps = topics["/objnav/step"]["messages"]
        assert [m["step"] for m in steps] == list(range(n))
        assert [m["action"] for m in steps] == ep.steps["action"].tolist()
        floor = topics["/map/floor"]
        meta = ep.metadata
        assert floor["schema"] == "foxglove.Grid" and floor["messages"][0]["column_count"] == meta["grid_cols"]
        assert floor["messages"][0]["data"] == meta["grid_rows"] * meta["grid_cols"]
        head = topics["/objnav/episode"]["messages"][0]
        assert (head["record_id"], head["scene"], head["target"]) == (ep.record_id, meta["scene"], meta["target"])
        summary = topics["/objnav/summary"]["messages"][0]
        assert (summary["success"], summary["steps"], summary["ended_by"]) == \
            (ep.summary["success"], ep.summary["steps"], ep.summary["ended_by"])
        assert summary["spl"] == pytest.approx(ep.summary["spl"])


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_flipped_byte_in_every_record_kind_is_found(recordings, compression, tmp_path):
    src = longest(recordings[compression])
    data = src.read_bytes()
    kinds = {}
    for kind, offset, size in top_records(data):
        kinds.setdefault(kind, []).append((offset, size))
    assert {"Header", "Schema", "Channel", "Chunk", "MessageIndex", "DataEnd", "Statistics", "ChunkIndex",
            "SummaryOffset"} <= set(kinds)
    footer = len(data) - 8 - 29
    targets = [(k, o, s) for k, spots in kinds.items() for o, s in spots[:2]] + [("Footer", footer, 29)]
    bad = tmp_path / "x.mcap"
    for kind, offset, size in targets:
        for at in (offset + 3, offset + size // 2, offset + size - 1):  # its length, its middle, its end
            flipped = bytearray(data)
            flipped[at] ^= 0x04
            bad.write_bytes(bytes(flipped))
            with pytest.raises(RecordingError, match=r"at byte \d+") as caught:
                read_episode(bad)
            assert str(bad) in str(caught.value)
            assert file_state(bad, tmp_path).state in ("damaged", "corrupt"), (kind, at)


def test_the_mcap_library_sees_the_chunk_crc_too(recordings, tmp_path):
    src = longest(recordings["none"])
    data = bytearray(src.read_bytes())
    chunk = [o for k, o, s in top_records(bytes(data)) if k == "Chunk"][2]
    data[chunk + 200] ^= 1  # inside frame or step bytes
    bad = tmp_path / "x.mcap"
    bad.write_bytes(bytes(data))
    with open(bad, "rb") as f, pytest.raises(Exception, match="crc"):
        list(StreamReader(f, validate_crcs=True).records)
    with pytest.raises(RecordingError, match=f"Chunk at byte {chunk}: CRC mismatch"):
        read_episode(bad)


def test_cuts_at_every_record_boundary_are_cuts_not_damage(recordings, tmp_path):
    src = longest(recordings["lz4"])
    data = src.read_bytes()
    records = top_records(data)
    first_chunk_end = next(o + s for k, o, s in records if k == "Chunk")
    part = tmp_path / "episodes" / ".x.mcap.part"
    part.parent.mkdir()
    full = read_episode(src)
    for kind, offset, size in records + [("end", len(data) - 8, 0)]:
        for cut in (offset, offset + size // 2):
            part.write_bytes(data[:cut])
            if cut < first_chunk_end:
                with pytest.raises(RecordingError, match="no objnav episode header"):
                    read_episode(part)
                continue
            ep = read_episode(part, frames=False)  # a .part: its whole steps, no error
            assert ep.integrity == "cut", (kind, cut)
            n = len(ep.steps["step"])
            assert np.array_equal(ep.steps["x"], full.steps["x"][:n])  # an exact prefix
    # the same cut in a finished .mcap is damage: the file was whole once
    mcap = tmp_path / "episodes" / "y.mcap"
    mcap.write_bytes(data[:len(data) // 2])
    with pytest.raises(RecordingError, match="cut short"):
        read_episode(mcap)


def test_damaged_middle_is_not_a_cut_and_repair_keeps_both_sides(recordings, tmp_path):
    rec = copy_recording(recordings["none"], tmp_path / "rec")
    path = longest(rec)
    whole = read_episode(path)
    data = bytearray(path.read_bytes())
    chunks = [o for k, o, s in top_records(bytes(data)) if k == "Chunk"]
    middle = chunks[len(chunks) // 2]
    data[middle + 3] ^= 0x40  # the middle chunk's length: reads past anything sensible
    path.write_bytes(bytes(data))
    ep = read_episode(path, salvage=True)
    assert ep.integrity == "damaged" and ep.problems[0].startswith(f"Chunk at byte {middle}: unreadable")
    assert ep.gaps and ep.summary is not None  # steps after the damage, and the summary, still read
    states, _ = verify(rec)
    assert [s.state for s in states if s.file.endswith(path.name)] == ["damaged"]
    assert data_main(["verify", str(rec)]) == 1

    assert data_main(["repair", str(rec)]) == 0
    fixed = read_episode(path)
    assert fixed.integrity == "complete" and fixed.summary["dropped_steps"] == sum(b - a - 1 for a, b in ep.gaps) > 0
    assert fixed.summary["success"] == whole.summary["success"]
    kept = fixed.steps["step"]
    assert kept[0] == 0 and kept[-1] == whole.steps["step"][-1]  # both sides of the hole
    assert np.array_equal(fixed.frames, whole.frames[kept])
    # the repaired summary carries the episode's last time, not the repair's
    assert fixed.summary is not None and _summary_time(path) == int(fixed.steps["log_time_ns"][-1])
    row = Recording(rec).index.filter(__import__("pyarrow").compute.equal(
        Recording(rec).index.column("file"), f"episodes/{path.name}")).to_pylist()[0]
    assert row["status"] == "gaps"
    with pytest.raises(RecordingError, match="lost to damage"):
        load_sequence(path)
    assert data_main(["verify", str(rec)]) == 0
    with open(path, "rb") as f:
        list(StreamReader(f, validate_crcs=True).records)


def _summary_time(path: Path) -> int:
    with open(path, "rb") as f:
        return next(m.log_time for _, c, m in make_reader(f).iter_messages(topics=["/objnav/summary"]))


def test_a_flipped_message_index_is_damage_and_repair_mends_it_whole(recordings, tmp_path):
    rec = copy_recording(recordings["none"], tmp_path / "rec")
    path = longest(rec)
    whole = read_episode(path)
    data = bytearray(path.read_bytes())
    index = [o for k, o, s in top_records(bytes(data)) if k == "MessageIndex"][1]
    data[index + 3] ^= 0x10  # its length
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=f"MessageIndex at byte {index}"):
        read_episode(path)
    ep = read_episode(path, salvage=True)
    assert len(ep.steps["step"]) == len(whole.steps["step"])  # every step still read, none lost
    assert data_main(["repair", str(rec)]) == 0
    fixed = read_episode(path)
    assert fixed.integrity == "complete" and not fixed.gaps and fixed.summary["dropped_steps"] == 0
    assert np.array_equal(fixed.frames, whole.frames)


def test_one_bad_file_never_sinks_the_recording(recordings, tmp_path, capsys):
    rec = copy_recording(recordings["zstd"], tmp_path / "rec")
    files = sorted((rec / "episodes").glob("*.mcap"))
    bad = files[0]
    data = bytearray(bad.read_bytes())
    data[[o for k, o, s in top_records(bytes(data)) if k == "Chunk"][0] + 100] ^= 0xFF  # the header's chunk
    bad.write_bytes(bytes(data))
    (rec / "index.parquet").unlink()
    table, problems = build_index(rec)
    assert table.num_rows == len(files) - 1 and len(problems) == 1 and bad.name in problems[0]
    assert "at byte" in problems[0]
    assert len(list(Recording(rec).episodes(frames=False))) == len(files) - 1
    png = tmp_path / "all.png"
    assert view_main([*map(str, files), "--png", str(png)]) == 0 and png.exists()
    assert "skipped:" in capsys.readouterr().err
    stream = ReplayStream(tuple(files), load_sequence, seed=0, on_skip=lambda line: skipped.append(line))
    skipped: list[str] = []
    got = [stream.next() for _ in range(2 * len(files))]
    stream.close()
    assert len(got) == 2 * len(files) and len(skipped) == 1 and bad.name in skipped[0]
    assert data_main(["repair", str(rec)]) == 1  # the header is gone: nothing to mend, and it says so
    assert "not mended" in capsys.readouterr().err


def test_verify_lists_what_is_wrong_and_shows_progress(recordings, tmp_path, capsys):
    """By default verify names only the files that are not complete or are left as .part (a
    recording may hold 100,000 files), with its progress on stderr; --all names every file."""
    rec = copy_recording(recordings["none"], tmp_path / "rec")
    files = sorted((rec / "episodes").glob("*.mcap"))
    assert data_main(["verify", str(rec)]) == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines() == [f"{len(files)} files: {len(files)} complete, 0 repaired, 0 truncated, "
                                         "0 damaged, 0 corrupt; index current"]
    assert f"verifying: {len(files)}/{len(files)} files" in captured.err
    assert data_main(["verify", str(rec), "--all"]) == 0
    listed = capsys.readouterr().out.splitlines()[:-1]
    assert [line.split()[-1] for line in listed] == [f"episodes/{f.name}" for f in files]
    files[0].write_bytes(files[0].read_bytes()[:3000])  # cut inside its data
    files[1].rename(files[1].with_name(f".{files[1].name}.part"))  # finished, not renamed
    assert data_main(["verify", str(rec)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 4 and not out[0].startswith("complete") and files[0].name in out[0]
    assert out[1].startswith("complete") and f".{files[1].name}.part" in out[1]
    assert "index STALE" in out[2] and out[3].startswith("run `objnav-data repair")


def test_repair_clears_empty_and_header_only_parts(recordings, tmp_path, capsys):
    rec = copy_recording(recordings["none"], tmp_path / "rec")
    src = longest(rec)
    data = src.read_bytes()
    (rec / "episodes" / ".000007_lost.mcap.part").write_bytes(b"")
    (rec / "episodes" / ".000008_lost.mcap.part").write_bytes(data[:31])  # magic and header record
    assert data_main(["verify", str(rec)]) == 1
    assert data_main(["repair", str(rec)]) == 0
    out = capsys.readouterr().out
    assert out.count("removed") >= 2 and "record it again" in out
    assert not list((rec / "episodes").glob(".*.part"))
    assert data_main(["verify", str(rec)]) == 0


def test_a_foreign_file_on_the_episode_topic_is_not_indexed(recordings, tmp_path):
    from mcap.writer import Writer

    rec = copy_recording(recordings["none"], tmp_path / "rec")
    with open(rec / "episodes" / "foreign.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("objnav.EpisodeStart", "protobuf", b"")
        cid = w.register_channel("/objnav/episode", "protobuf", sid)
        w.add_message(cid, 0, b"", 0)  # an EpisodeStart with every field empty
        w.finish()
    table, problems = build_index(rec)
    assert "foreign.mcap" not in " ".join(table.column("file").to_pylist())
    assert any("no record or episode id" in p for p in problems)


def test_a_copied_episode_file_is_named_and_read_once(recordings, tmp_path, capsys):
    rec = copy_recording(recordings["none"], tmp_path / "rec")
    original = sorted((rec / "episodes").glob("*.mcap"))[0]
    copy = rec / "episodes" / "000000_a_copy.mcap"  # sorts first: the file named after its record still wins
    shutil.copy(original, copy)
    capsys.readouterr()
    assert data_main(["verify", str(rec)]) == 1
    out = capsys.readouterr().out
    assert "duplicate" in out and "episodes/000000_a_copy.mcap" in out and f"as episodes/{original.name}" in out
    assert "1 duplicate" in out and "remove one file of each copy" in out
    r = Recording(rec)
    assert r.index.num_rows == 3 and "000000_a_copy.mcap" not in " ".join(r.index.column("file").to_pylist())
    assert any("(a copy)" in p for p in r.problems)
    ids = [ep.record_id for ep in r.episodes(frames=False)]
    assert len(ids) == len(set(ids)) == 3  # replay and the tables read it once
    assert data_main(["repair", str(rec)]) == 1  # which file to drop is the user's call: both stay
    said = capsys.readouterr()
    assert "not mended: episodes/000000_a_copy.mcap" in said.err + said.out
    assert copy.exists() and original.exists()
    copy.unlink()
    assert data_main(["verify", str(rec)]) == 0


def test_repair_and_index_wait_for_the_recorder(recordings, tmp_path, capsys):
    """While a recorder holds the recording (its .part files are episodes in flight), repair and
    index refuse at once in one line, and verify says why it sees .part files."""
    from objnav_data.recording.lock import WriterLock

    rec = copy_recording(recordings["none"], tmp_path / "rec")
    before = (rec / "index.parquet").read_bytes()
    recorder = WriterLock(rec, "objnav-record (a test)")
    try:
        capsys.readouterr()
        for command in ("repair", "index"):
            assert data_main([command, str(rec)]) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "objnav-record (a test)" in err and "is writing this recording" in err
        assert (rec / "index.parquet").read_bytes() == before
        data_main(["verify", str(rec)])
        assert "is writing this recording: its .part files are episodes in flight" in capsys.readouterr().out
    finally:
        recorder.release()
    assert data_main(["repair", str(rec)]) == 0 and data_main(["index", str(rec)]) == 0
    WriterLock(rec, "a recorder after them").release()  # repair and index let the lock go again


def test_old_files_without_crcs_still_read(recordings, tmp_path):
    """Files written before CRCs (zeros: "not available" in MCAP) read as before."""
    src = longest(recordings["none"])
    data = bytearray(src.read_bytes())
    for kind, offset, size in top_records(bytes(data)):
        if kind == "Chunk":
            data[offset + 9 + 24:offset + 9 + 28] = b"\0\0\0\0"
        elif kind == "DataEnd":
            data[offset + 9:offset + 13] = b"\0\0\0\0"
    old = tmp_path / "old.mcap"
    old.write_bytes(bytes(data))
    ep = read_episode(old)
    assert ep.integrity == "complete" and len(ep.steps["step"]) == len(read_episode(src).steps["step"])
    os.remove(old)


def test_one_writer_per_recording(recordings, tmp_path, capsys):
    import subprocess
    import sys

    from objnav_data.errors import ObjnavError
    from objnav_data.recording.lock import WriterLock

    args = ["--episodes", "1", "--size", "32", "--split", "val"]
    assert record_main(["--out", str(recordings["none"]), *args]) == 2  # an existing recording is never mixed
    err = capsys.readouterr().err
    assert "already holds a recording" in err and err.count("\n") == 1
    target = tmp_path / "new"
    target.mkdir()
    held = WriterLock(target, "a test")
    assert record_main(["--out", str(target), *args]) == 2  # a second writer fails at once
    err = capsys.readouterr().err
    assert "a test (pid" in err and err.count("\n") == 1
    held.release()
    assert record_main(["--out", str(target), *args]) == 0
    WriterLock(target, "after").release()  # released when the recorder finished
    # a holder killed with SIGKILL leaves no lock behind
    code = f"from objnav_data.recording.lock import WriterLock; WriterLock({str(tmp_path)!r}, 'x'); print('held', flush=True); " \
           "import time; time.sleep(60)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    with pytest.raises(ObjnavError, match="x \\(pid"):
        WriterLock(tmp_path, "y")
    proc.kill()
    proc.wait()
    WriterLock(tmp_path, "y").release()
    file_out = tmp_path / "afile"
    file_out.write_text("x")
    assert record_main(["--out", str(file_out), *args]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_the_writer_thread_writes_the_periodic_index_itself(tmp_path):
    """With the writer thread the every-N-episodes index is written on it, after those episodes' files."""
    from objnav_data.env import make_env
    from objnav_data.env.policies import ExpertPolicy
    from objnav_data.recording.writer import RecorderOptions, RecordingWriter

    def read_index(directory):
        return pq.read_table(directory / "index.parquet")

    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=6, width=32, height=32, order="sequential")
    w = RecordingWriter(tmp_path / "r", RecorderOptions(writer="thread"), index_every=2)
    for k in range(5):
        obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
        ep, done, policy = w.begin(info["episode_start"], obs, info["record"], policy="expert"), False, ExpertPolicy()
        while not done:
            a = policy(env)
            obs, _, term, trunc, info = env.step(a)
            done = ep.step(a, obs, info["record"], info.get("episode_end"))
        w.finished(ep)
        if k == 3:
            w._thread.join()  # the index the thread wrote after episode 4 (k == 3)
            mid = read_index(tmp_path / "r")
            assert mid.num_rows == 4 and mid.column("bytes").null_count == 0
    w.close()
    index = read_index(tmp_path / "r")
    files = sorted((tmp_path / "r" / "episodes").glob("*.mcap"))
    assert index.num_rows == 5 and index.column("bytes").to_pylist() == [p.stat().st_size for p in files]
    assert w.bytes == sum(p.stat().st_size for p in files)
    assert data_main(["verify", str(tmp_path / "r")]) == 0


def _index_row(k: int, **values) -> dict:
    row = {"record_id": f"{k:06d}_ep", "episode_id": f"ep{k}", "scene": "Procedural_Train0", "target": "Mug",
           "split": "train", "difficulty": ("easy", "medium", "hard", None)[k % 4], "policy": "ppo",
           "backend": "embedded", "steps": 3 + k % 5, "success": k % 3 == 0, "spl": 0.5, "path_length": 0.25 * k,
           "shortest_path_length": None if k % 7 == 0 else 1.0, "return_total": -0.01 * k, "ended_by": "stop",
           "status": "complete", "file": f"episodes/{k:06d}_ep.mcap", "bytes": 1000 + k}
    return {**row, **values}


def test_the_index_rewritten_in_parts_equals_the_index_written_at_once(tmp_path):
    from objnav_data.recording.schema import IndexFile, write_index

    rows = [_index_row(k) for k in (5, 3, 9, 0, 7, 1, 8, 2, 6, 4)]  # out of order: the index sorts them
    (tmp_path / "once").mkdir()
    (tmp_path / "parts").mkdir()
    once = pq.read_table(write_index(tmp_path / "once", rows))
    index = IndexFile(tmp_path / "parts")
    assert pq.read_table(index.write()).num_rows == 0  # an empty recording has an empty index
    for lo, hi in ((0, 3), (3, 3), (3, 7), (7, 10), (10, 10)):  # in parts, once nothing new
        index.add(rows[lo:hi])
        assert pq.read_table(index.write()).num_rows == hi
    parts = pq.read_table(tmp_path / "parts" / "index.parquet")
    drop = ["recording_id", "episode_uid"]  # each directory has its own recording id
    assert parts.drop(drop).equals(once.drop(drop)) and parts.num_rows == 10
    assert parts.column("record_id").to_pylist() == sorted(r["record_id"] for r in rows)
    assert index.bytes == sum(r["bytes"] for r in rows)


def test_the_periodic_index_is_rewritten_every_n_episodes_then_every_tenth_more(tmp_path, monkeypatch):
    """A long recording's periodic index costs O(1) an episode: after 10 x index_every episodes it is
    rewritten when the episodes have grown by a tenth (it was every index_every: quadratic)."""
    from objnav_data.recording import schema
    from objnav_data.recording.writer import RecorderOptions, RecordingWriter

    written = []
    real = schema.IndexFile.write
    monkeypatch.setattr(schema.IndexFile, "write", lambda self: (written.append(self.num_rows), real(self))[1])

    class Finished:  # what RecordingWriter.finished reads of an episode
        def __init__(self, k):
            self.k, self.bytes = k, 1000 + k

        def index_row(self):
            return _index_row(self.k, bytes=None)

    w = RecordingWriter(tmp_path / "r", RecorderOptions(writer="inline"), index_every=10)
    for k in range(250):
        w.finished(Finished(k))
        assert len(w._new) < 25  # rows are kept as Python only until the index has them
    w.close()
    assert written == [10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 121, 133, 146, 160, 176, 193, 212, 233, 250]
    index = pq.read_table(tmp_path / "r" / "index.parquet")
    assert index.num_rows == 250 and index.column("bytes").to_pylist() == [1000 + k for k in range(250)]


@pytest.mark.parametrize("writer", ["thread"])
def test_the_writer_thread_writes_what_inline_writes(tmp_path, writer):
    inline = record(tmp_path / "inline", "zstd", writer="inline")
    assert record_main(["--out", str(tmp_path / writer), "--episodes", "3", "--size", "32", "--policy", "expert",
                        "--split", "val", "--compression", "zstd", "--flush-every", "4", "--writer", writer]) == 0
    a, b = Recording(inline), Recording(tmp_path / writer)
    assert a.index.column("bytes").to_pylist() and b.index.column("bytes").null_count == 0
    for x, y in zip(a.episodes(), b.episodes()):
        assert x.record_id == y.record_id and np.array_equal(x.frames, y.frames)
        for name in x.steps:
            if name != "log_time_ns":
                assert np.array_equal(x.steps[name], y.steps[name]), name
        assert x.summary == y.summary
    assert data_main(["verify", str(tmp_path / writer)]) == 0
