"""Recorder and reader: round trip, index, Rerun decoding, crash safety, bad input, re-simulation."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from killing import kill_when
from objnav_data.cli.main import main as data_main
from objnav_data.env import make_env
from objnav_data.env.policies import ExpertPolicy
from objnav_data.cli.record import main as record_main
from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from objnav_data.recording.reader import Recording, RecordingError, read_episode

SIZE = 48


def record_with_api(out: Path, n: int, codec: str, seed: int = 0):
    """Record n expert episodes through the Python API, keeping what the env produced."""
    env = make_env(split="val", procedural_scenes=3, episodes_per_scene=12, width=SIZE, height=SIZE,
                   order="sequential", reward="explore-till-seen-count", seed=seed)
    writer = RecordingWriter(out, RecorderOptions(image_codec=codec, flush_every=3), meta={"test": True})
    truth = {}
    policy = ExpertPolicy()
    for k in range(n):
        obs, info = env.reset()
        policy.reset()
        ep = writer.begin(info["episode_start"], obs, info["record"], policy="expert")
        frames, poses, actions, rewards = [obs["rgb"]], [info["position"] + (info["rotation"], info["horizon"])], [], []
        done = False
        while not done:
            a = policy(env)
            obs, r, term, trunc, info = env.step(a)
            done = ep.step(a, obs, info["record"], info.get("episode_end"), policy_out={"log_prob": -0.5, "values": [1.0, 2.0],
                                                                   "action_probs": np.full(6, 1 / 6)})
            frames.append(obs["rgb"])
            poses.append(info["position"] + (info["rotation"], info["horizon"]))
            actions.append(a)
            rewards.append(r)
        writer.finished(ep)
        truth[ep.record_id] = (np.stack(frames), np.array(poses), np.array(actions), np.array(rewards), info)
    writer.close()
    env.close()
    return truth


@pytest.fixture(scope="module")
def raw_recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "raw"
    return out, record_with_api(out, 20, "raw")


def test_round_trip_raw_exact(raw_recording):
    out, truth = raw_recording
    rec = Recording(out)
    assert len(rec) == 20
    for ep in rec.episodes():
        frames, poses, actions, rewards, info = truth[ep.record_id]
        assert np.array_equal(ep.frames, frames)
        assert np.array_equal(ep.poses, poses)
        assert np.array_equal(ep.actions, actions) and np.array_equal(ep.rewards, rewards)
        assert ep.summary["success"] == info["success"] and ep.summary["spl"] == pytest.approx(info["spl"])
        assert not ep.truncated and ep.steps["action"][-1] == -1  # the final observation has no action
        assert ep.log_probs is not None and np.all(ep.log_probs == -0.5)
        assert ep.values.shape == (len(actions), 2) and ep.action_probs.shape == (len(actions), 6)
        b = ep.breakdown
        assert np.allclose(sum(b.values()), ep.rewards)
        counts = ep.final_counts
        assert counts.sum() == len(actions) + 1  # every observation counted once


def test_episode_headers_and_maps_decode_whole_in_every_file(raw_recording):
    """Each file's header, floor and visit maps, read with the `mcap` library (CRCs checked): its own
    ids and times, the scene's grid and config (the episodes of a scene share their serialized
    parts), and visit counts equal to the steps' own cells."""
    import json

    from foxglove_schemas_protobuf.Grid_pb2 import Grid
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap.reader import make_reader
    from objnav_data.recording.schema import EpisodeStart

    out, truth = raw_recording
    rec = Recording(out)
    scenes = set()
    for ep in rec.episodes(frames=False):
        with open(out / "episodes" / f"{ep.record_id}.mcap", "rb") as f:
            msgs: dict = {}
            for _, channel, message in make_reader(f, validate_crcs=True).iter_messages():
                msgs.setdefault(channel.topic, []).append(message)
        (head,) = [EpisodeStart.FromString(m.data) for m in msgs["/objnav/episode"]]
        assert head.record_id == ep.record_id and head.policy == "expert" and head.scene == ep.metadata["scene"]
        assert json.loads(head.env_config_json)["width"] == SIZE and head.width == SIZE and head.image_codec == "raw"
        cells = np.array(head.reachable_cells)
        assert len(cells) == head.n_grid == len(set(cells.tolist())) > 0
        scenes.add(head.scene)
        for topic, cls in (("/map/floor", Grid), ("/map/floor_image", RawImage)):
            (m,) = msgs[topic]
            floor = cls.FromString(m.data)
            assert floor.timestamp.ToNanoseconds() == m.log_time
            expect = np.zeros(head.grid_rows * head.grid_cols, np.uint8)
            expect[cells] = 255
            assert floor.data == expect.tobytes()
        assert Grid.FromString(msgs["/map/floor"][0].data).fields[0].name == "reachable"
        visits = [Grid.FromString(m.data) for m in msgs["/map/visits"]]
        assert [v.timestamp.ToNanoseconds() for v in visits] == [m.log_time for m in msgs["/map/visits"]]
        assert all(v.fields[0].name == "visits" and v.cell_stride == 2 for v in visits)
        final = np.frombuffer(visits[-1].data, np.uint16)[cells]
        assert np.array_equal(final, np.bincount(ep.steps["cell"], minlength=len(cells)))  # each observation once
        assert RawImage.FromString(msgs["/map/visits_image"][-1].data).data == visits[-1].data
    assert len(scenes) < len(rec)  # several episodes per scene: the shared parts were used again


def test_a_files_first_chunk_holds_its_header_and_first_steps(raw_recording):
    """A file's chunks are cut every `flush_every` (3) steps and at the end, and no chunk holds the
    header alone (a chunk costs the writer ~50 us of Python; a header alone saves nothing from a kill)."""
    from mcap.reader import make_reader

    out, truth = raw_recording
    for record_id, (frames, *_) in truth.items():
        actions = len(frames) - 1
        with open(out / "episodes" / f"{record_id}.mcap", "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            first = {summary.channels[c].topic for c in summary.chunk_indexes[0].message_index_offsets}
        assert len(summary.chunk_indexes) == (actions - 1) // 3 + 1
        assert {"/objnav/episode", "/map/floor", "/camera/rgb", "/objnav/step"} <= first


def test_round_trip_png_exact(tmp_path):
    truth = record_with_api(tmp_path / "png", 3, "png")
    for ep in Recording(tmp_path / "png").episodes():
        assert np.array_equal(ep.frames, truth[ep.record_id][0])


def test_jpeg_is_close(tmp_path):
    truth = record_with_api(tmp_path / "jpg", 2, "jpeg")
    for ep in Recording(tmp_path / "jpg").episodes():
        err = np.abs(ep.frames.astype(int) - truth[ep.record_id][0].astype(int)).mean()
        assert err < 6


def test_index_filters_and_random_access(raw_recording):
    out, truth = raw_recording
    rec = Recording(out)
    cols = set(rec.index.column_names)
    assert {"episode_id", "scene", "target", "split", "difficulty", "steps", "success", "spl", "path_length",
            "shortest_path_length", "status"} <= cols
    scene = rec.index.column("scene")[0].as_py()
    sub = rec.select(scene=scene, success=True)
    assert sub.num_rows >= 1 and set(sub.column("scene").to_pylist()) == {scene}
    hard = rec.select(difficulty="hard")  # a dictionary column: filtered by its values, unknown ones match nothing
    assert hard.num_rows == rec.index.column("difficulty").to_pylist().count("hard")
    assert rec.select(difficulty=["hard", "extreme"]).num_rows == hard.num_rows and not rec.select(difficulty="x").num_rows
    with pytest.raises(RecordingError, match=r"select\(split=5\): split takes string values"):
        rec.select(split=5)
    rid = rec.index.column("record_id")[3].as_py()
    assert rec.episode(rid).record_id == rid
    eid = rec.index.column("episode_id")[3].as_py()
    assert rec.episode(eid).metadata["episode_id"] == eid
    with pytest.raises(RecordingError, match="no episode"):
        rec.episode("nope")
    # streaming: episodes() is a generator, decoding one file at a time
    it = rec.episodes(frames=False)
    first = next(it)
    assert first.frames is None and len(first.steps["step"]) > 0


def test_steps_command_and_index_rebuild(raw_recording, tmp_path, capsys):
    out, truth = raw_recording
    assert data_main(["steps", str(out), "--out", str(tmp_path / "steps.parquet")]) == 0
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "steps.parquet")
    n = sum(len(v[2]) + 1 for v in truth.values())
    assert table.num_rows == n and {"reward", "r_explore", "x", "yaw", "count_bonus"} <= set(table.column_names)
    err = capsys.readouterr().err  # progress; not a terminal: whole lines, the first and the last
    assert err.splitlines() == ["reading: 1/20 episodes", "reading: 20/20 episodes"] and "\r" not in err
    index = pq.read_table(out / "index.parquet")
    (out / "index.parquet").unlink()
    assert Recording(out).index.num_rows == 20  # a lost index is rebuilt from the files
    assert data_main(["index", str(out)]) == 0
    assert pq.read_table(out / "index.parquet").equals(index)
    assert capsys.readouterr().err.endswith("indexing: 20/20 files\n")


def test_rerun_decodes_foxglove_and_step_fields(raw_recording, tmp_path):
    out, _ = raw_recording
    rerun = Path(sys.executable).with_name("rerun")
    mcap_file = sorted((out / "episodes").glob("*.mcap"))[0]
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    info = subprocess.run([rerun, "mcap", "info", mcap_file], capture_output=True, text=True, env=env)
    assert info.returncode == 0 and "foxglove.RawImage" in info.stdout and "objnav.Step" in info.stdout
    check = subprocess.run([rerun, "mcap", "check", mcap_file], capture_output=True, text=True, env=env)
    assert check.returncode == 0
    rrd = tmp_path / "ep.rrd"
    conv = subprocess.run([rerun, "mcap", "convert", mcap_file, "-o", rrd], capture_output=True, text=True, env=env)
    assert conv.returncode == 0, conv.stderr
    printed = subprocess.run([rerun, "rrd", "print", "-v", rrd], capture_output=True, text=True, env=env).stdout
    assert "/camera/rgb@Image:buffer" in printed  # Foxglove RawImage -> Rerun Image
    assert "/agent/pose@InstancePoses3D:translations" in printed  # PoseInFrame -> InstancePoses3D
    assert "/map/visits_image@Image:buffer" in printed  # visit counts shown as an image
    assert "/objnav/step@objnav.Step:message" in printed
    typed = subprocess.run([rerun, "rrd", "print", "-vv", rrd], capture_output=True, text=True, env=env).stdout
    assert '"reward": non-null Float64' in typed and '"target_visible": non-null Boolean' in typed


def test_bad_inputs_one_line_exit_2(raw_recording, tmp_path, capsys):
    assert data_main(["verify", str(tmp_path / "missing")]) == 2
    assert "not a recording directory" in capsys.readouterr().err
    bad = tmp_path / "bad"
    (bad / "episodes").mkdir(parents=True)
    (bad / "episodes" / "x.mcap").write_bytes(b"this is not an mcap file at all")
    with open(bad / "episodes" / "log.mcap", "wb") as f:  # an MCAP of another schema
        w = Writer(f)
        w.start()
        sid = w.register_schema("foxglove.Log", "jsonschema", b"{}")
        cid = w.register_channel("/log", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_episode(bad / "episodes" / "x.mcap")
    with pytest.raises(RecordingError, match="not an objnav episode recording"):
        read_episode(bad / "episodes" / "log.mcap")
    # the rest of a recording stays readable around a corrupt file
    src = sorted((raw_recording[0] / "episodes").glob("*.mcap"))[0]
    (bad / "episodes" / src.name).write_bytes(src.read_bytes())
    rec = Recording(bad)
    assert rec.index.num_rows == 1 and len(rec.problems) == 2
    capsys.readouterr()
    assert data_main(["verify", str(bad)]) == 1
    out = capsys.readouterr().out
    assert out.count("corrupt") >= 2 and "1 complete" in out


def test_resimulation_matches(raw_recording):
    out, _ = raw_recording
    files = sorted((out / "episodes").glob("*.mcap"))
    assert record_main(["--resimulate", str(files[0])]) == 0
    assert record_main(["--resimulate", str(files[-1])]) == 0


def ctrl_c_recorder(out: Path, *flags: str) -> tuple[int, list[str], str]:
    """`objnav-record` into `out`, SIGINT to its process group (as a terminal's Ctrl-C) once five
    episode files are whole: its exit code, its stderr's lines but the progress line, and stderr."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "objnav_data.cli.record", "--out", str(out), "--size", "32",
                             "--policy", "expert", "--num-scenes", "1", *flags],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list((out / "episodes").glob("*.mcap"))
                                              if (out / "episodes").exists() else []) < 5:
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, [line for line in err.splitlines() if line.strip() and not line.startswith("recording:")], err


@pytest.mark.parametrize("writer", ["thread", "process"])
def test_ctrl_c_keeps_and_indexes_the_finished_episodes(tmp_path, capsys, writer):
    """SIGINT to a one-process recorder (to its process group, as a terminal's Ctrl-C: a writer
    process ignores it): exit 130, one line, and an index of exactly the finished files written
    before it exits (a recorder in one process keeps no periodic index)."""
    import pyarrow.parquet as pq

    out = tmp_path / "interrupted"
    code, lines, err = ctrl_c_recorder(out, "--episodes", "400", "--writer", writer)
    assert code == 130
    assert len(lines) == 1 and "finished episodes are kept and indexed" in lines[0], err
    assert "Traceback" not in err
    complete = sorted(p.stem for p in (out / "episodes").glob("*.mcap"))
    assert len(complete) >= 5
    assert sorted(pq.read_table(out / "index.parquet").column("record_id").to_pylist()) == complete
    code = data_main(["verify", str(out)])
    said = capsys.readouterr().out
    assert "index current" in said
    parts = list((out / "episodes").glob(".*.part"))
    assert code == (1 if parts else 0)  # an episode cut short is not complete until repaired


def test_ctrl_c_with_several_workers_ends_their_episodes_and_indexes_them(tmp_path, capsys):
    """SIGINT to a recorder with two worker processes (to its process group, as a terminal's
    Ctrl-C): the workers ignore it and the recorder has them end the episode each has in flight,
    so no file is cut, the index names every file, and `verify` exits 0 with nothing to repair."""
    import pyarrow.parquet as pq

    out = tmp_path / "interrupted"
    code, lines, err = ctrl_c_recorder(out, "--episodes", "2000", "--workers", "2")
    assert code == 130 and "Traceback" not in err
    assert len(lines) == 1 and "finished episodes are kept and indexed" in lines[0], err
    complete = sorted(p.stem for p in (out / "episodes").glob("*.mcap"))
    assert 5 <= len(complete) < 2000
    assert not list((out / "episodes").glob(".*.part"))
    assert sorted(pq.read_table(out / "index.parquet").column("record_id").to_pylist()) == complete
    assert f"the {len(complete)} finished episodes" in lines[0]
    assert data_main(["verify", str(out)]) == 0
    assert "index current" in capsys.readouterr().out


@pytest.mark.parametrize("writer", ["inline", "thread", "process"])
def test_an_interrupt_between_an_episodes_last_step_and_its_row_still_indexes_its_file(tmp_path, monkeypatch, writer):
    """Ctrl-C after an episode's last step went to the writer but before its index row was taken
    (the race a terminal's Ctrl-C can hit): the writer finishes that file, and the index lists it
    with the others, so the index names exactly the whole files."""
    import pyarrow.parquet as pq

    from objnav_data.env import EnvConfig
    from objnav_data.recording import rollouts

    real = RecordingWriter.finished
    calls = []

    def finished(self, episode):
        calls.append(episode.record_id)
        if len(calls) == 3:
            raise KeyboardInterrupt  # the third episode's steps are all handed over; its row is never made
        return real(self, episode)

    monkeypatch.setattr(RecordingWriter, "finished", finished)
    out = tmp_path / "r"
    config = rollouts.RecordConfig(out=str(out), episodes=6, writer=writer,
                                   env=EnvConfig(split="val", width=16, height=16, procedural_scenes=1))
    with pytest.raises(rollouts.RecordingInterrupted) as info:
        rollouts.record(config)
    whole = sorted(p.stem for p in (out / "episodes").glob("*.mcap"))
    assert whole == sorted(calls) and len(whole) == 3 and info.value.episodes == 3
    assert sorted(pq.read_table(out / "index.parquet").column("record_id").to_pylist()) == whole
    assert data_main(["verify", str(out)]) == 0



@pytest.mark.parametrize("writer", ["inline", "thread"])
def test_sigkill_mid_episode_then_repair(tmp_path, writer):
    """Killed mid-episode: every finished file complete, the cut one a prefix that repair ends. With
    the writer thread the files in flight are those of the last few steps handed over (at most
    writer_thread.DEPTH): an episode the stepping thread ended may still be among them."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "objnav_data.cli.record", "--out", str(out), "--episodes", "40", "--size", "32",
           "--policy", "expert", "--num-scenes", "1", "--flush-every", "2", "--writer", writer]
    first_size = {}  # a .part's size when first seen: its header, flushed at once

    def episode_in_flight() -> bool:
        done = list((out / "episodes").glob("*.mcap")) if (out / "episodes").exists() else []
        parts = list((out / "episodes").glob(".*.part")) if (out / "episodes").exists() else []
        if len(done) < 3 or not parts:
            return False
        try:
            size = parts[0].stat().st_size
        except FileNotFoundError:
            return False
        if size == 0:  # created, header not written yet (a loaded machine can see this)
            return False
        first = first_size.setdefault(parts[0].name, size)
        return size > first + 6000  # a few step chunks on top of the header

    kill_when(cmd, episode_in_flight, timeout=120, poll=0.005)
    complete = sorted((out / "episodes").glob("*.mcap"))
    parts = sorted((out / "episodes").glob(".*.part"))
    assert len(complete) >= 3 and (len(parts) == 1 if writer == "inline" else 1 <= len(parts) <= 3)
    rec = Recording(out)
    cuts = [read_episode(p) for p in parts]
    kept = [c for c in cuts if len(c.steps["step"])]  # a part the thread had only opened holds no step
    assert kept and all(c.frames.shape[0] == len(c.steps["step"]) for c in kept)
    assert len(kept[0].steps["step"]) >= (2 if writer == "inline" else 1)
    status = rec.index.column("status").to_pylist()
    assert rec.index.num_rows == len(complete) + len(kept)
    # cut mid-episode, or killed at the rename
    assert status.count("truncated") == sum(c.truncated for c in kept)
    for p in complete:
        assert not read_episode(p, frames=False).truncated
    assert data_main(["repair", str(out)]) == 0
    assert not list((out / "episodes").glob(".*.part"))
    rec = Recording(out)
    assert rec.index.num_rows == len(complete) + len(kept)
    for cut in kept:
        repaired = rec.episode(cut.record_id)
        assert len(repaired.steps["step"]) == len(cut.steps["step"]) and not repaired.path.name.endswith(".part")
        assert repaired.summary["ended_by"] == ("truncated" if cut.truncated else cut.summary["ended_by"])
    assert data_main(["verify", str(out)]) == 0


def test_record_cli_workers_and_summary(tmp_path, capsys):
    out = tmp_path / "cli"
    code = record_main(["--out", str(out), "--episodes", "4", "--size", "32", "--workers", "2", "--num-scenes", "1",
                        "--image-codec", "png", "--compression", "zstd"])
    assert code == 0
    text = capsys.readouterr().out
    assert "recorded 4 episodes" in text and "success" in text and "MB" in text
    # the start (the workers' envs made) told apart from the recording's own rate
    total, start, rate = re.search(r"in ([\d.]+) s \(([\d.]+) s to start, then ([\d,]+) steps/s\)", text).groups()
    assert 0 < float(start) <= float(total) and int(rate.replace(",", "")) > 0
    rec = Recording(out)
    assert rec.index.num_rows == 4 and set(rec.index.column("policy").to_pylist()) == {"expert"}
    meta = rec.meta
    assert meta["config"]["workers"] == 2 and "versions" in meta and meta["seed"] == 0
    capsys.readouterr()
    assert record_main(["--out", str(tmp_path / "x"), "--scenes", "robothor-2021",
                        "--dataset", str(tmp_path / "no-such-dataset")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dataset directory not found" in err


def test_repair_rewrites_a_cut_file_as_valid_mcap(tmp_path):
    """A file cut mid-episode (no summary): repair keeps its whole steps and closes it properly."""
    from mcap.reader import make_reader

    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=12, width=32, height=32)
    writer = RecordingWriter(tmp_path / "cut", RecorderOptions(flush_every=2))
    obs, info = env.reset(seed=0)
    ep = writer.begin(info["episode_start"], obs, info["record"], "random")
    for a in (1, 0, 2, 0, 0, 1, 0):  # never Stop
        obs, r, term, trunc, info = env.step(a)
        ep.step(a, obs, info["record"], info.get("episode_end"))
    ep.abort()  # flushed and left as a .part, as a kill after the last flush leaves it
    part = next((tmp_path / "cut" / "episodes").glob(".*.part"))
    cut = read_episode(part)
    assert cut.truncated and len(cut.steps["step"]) == 7
    assert data_main(["repair", str(tmp_path / "cut")]) == 0
    fixed = sorted((tmp_path / "cut" / "episodes").glob("*.mcap"))
    assert len(fixed) == 1 and not list((tmp_path / "cut" / "episodes").glob(".*.part"))
    again = read_episode(fixed[0])
    assert again.summary["ended_by"] == "truncated" and again.summary["steps"] == 7
    assert np.array_equal(again.frames, cut.frames) and np.array_equal(again.poses, cut.poses)
    with open(fixed[0], "rb") as f:  # a complete MCAP to the mcap library: summary and index
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == sum(1 for _ in reader.iter_messages())
    assert Recording(tmp_path / "cut").index.column("status").to_pylist() == ["truncated"]
    assert data_main(["verify", str(tmp_path / "cut")]) == 0


def test_progress_redraws_on_a_terminal_and_writes_lines_elsewhere(monkeypatch):
    """A log file or CI gets whole lines (at most one every 10 s, and the last); a terminal one line
    redrawn in place, ended once."""
    import io

    from objnav_data.progress import Progress, ProgressLine

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True
    for stream, expected in ((io.StringIO(), "counting: 1/3 files\ncounting: 3/3 files\n"),
                             (Terminal(), "\rcounting: 1/3 files\rcounting: 2/3 files\rcounting: 3/3 files\n")):
        monkeypatch.setattr(sys, "stderr", stream)
        progress = Progress("counting", line=ProgressLine(every_s=0.0))  # a terminal redraws every report
        for k in range(1, 4):
            progress(k, 3)
        assert stream.getvalue() == expected


def test_one_serialized_stamp_fits_every_stamped_message():
    """The writer encodes a step's time once and appends it to each message (protobuf merges
    concatenated fields): that holds while `timestamp` is field 1 of every schema it stamps."""
    from objnav_data.recording.episode_messages import STAMPED, stamp

    t_ns = 1_765_000_000_123_456_789
    for cls in STAMPED:
        field = cls.DESCRIPTOR.fields_by_name["timestamp"]
        assert field.number == 1 and field.message_type.full_name == "google.protobuf.Timestamp"
        direct = cls(frame_id="world")
        direct.timestamp.FromNanoseconds(t_ns)
        merged = cls.FromString(cls(frame_id="world").SerializeToString() + stamp(t_ns))
        assert merged == direct and merged.timestamp.ToNanoseconds() == t_ns


def test_the_auto_writer_is_the_process_in_one_local_process_where_the_log_is_used(monkeypatch):
    from objnav_data.env import EnvConfig
    from objnav_data.recording import rollouts
    from objnav_data.recording.rollouts import RecordConfig

    def chosen(**kw) -> str:
        size = kw.pop("size", 64)
        env = EnvConfig(split="val", width=size, height=size)
        return RecordConfig(out="x", env=env, **kw).recorder_options().writer

    assert RecordConfig().writer == "auto"
    monkeypatch.setattr(rollouts, "ORDERED", True)
    assert chosen(episodes=20, size=224) == "process" and chosen(episodes=5000, size=64) == "process"
    assert chosen(episodes=1000, workers=2) == "thread"  # the cores are the workers'
    assert chosen(episodes=1000, backend="ray") == "thread"
    monkeypatch.setattr(rollouts, "ORDERED", False)  # every message would take the pipe
    assert chosen(episodes=1000) == "thread"
    assert chosen(episodes=10, writer="process") == "process" and chosen(episodes=2000, writer="inline") == "inline"
    with pytest.raises(Exception, match="writer"):
        RecordConfig(writer="fast")


def test_recording_json_says_which_writer_auto_took(tmp_path):
    import json

    assert record_main(["--out", str(tmp_path / "r"), "--episodes", "2", "--size", "16", "--num-scenes", "1"]) == 0
    meta = json.loads((tmp_path / "r" / "recording.json").read_text())
    from objnav_data.recording.step_log import ORDERED

    assert meta["config"]["writer"] == "auto" and meta["writer"] == ("process" if ORDERED else "thread")


@pytest.mark.parametrize("writer", ["inline", "thread", "process"])
def test_end_in_flight_indexes_an_episode_stopped_between_its_last_step_and_its_row(tmp_path, writer):
    """A training run stopped after an episode's last step went to the writer but before `finished()`
    (a vector step's two halves): `end_in_flight` indexes its whole file as it is, beside an episode
    cut mid-way (repaired, truncated) and one already indexed (not twice), so `verify` finds the
    index current."""
    import pyarrow.parquet as pq

    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=4, width=16, height=16, order="sequential")
    out = tmp_path / "r"
    w = RecordingWriter(out, RecorderOptions(writer=writer), meta={"test": True})
    policy = ExpertPolicy()
    in_flight = []
    for cut in (False, True, False):
        obs, info = env.reset()
        policy.reset()
        ep = w.begin(info["episode_start"], obs, info["record"], policy="expert")
        done = False
        while not done:
            a = policy(env)
            obs, _, term, trunc, info = env.step(a)
            done = ep.step(a, obs, info["record"], info.get("episode_end"))
            if cut and info["record"].step == 2:
                break
        in_flight.append(ep)
    w.finished(in_flight[2])  # ... and one whose row was taken, still listed in flight: indexed once
    w.end_in_flight(in_flight)
    w.close()
    env.close()
    rows = pq.read_table(out / "index.parquet").to_pylist()
    assert sorted((r["record_id"], r["status"]) for r in rows) == [(in_flight[0].record_id, "complete"),
                                                                    (in_flight[1].record_id, "truncated"),
                                                                    (in_flight[2].record_id, "complete")]
    assert data_main(["verify", str(out)]) == 0
