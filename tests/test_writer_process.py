"""The recorder's writer process (`RecorderOptions(writer="process")`): the same files as the
inline writer, one message per vector step, errors and deaths of the child raised in the caller,
and crash safety when the recording process is killed."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from behaviour_digest import recording_digest
from killing import kill_when
from objnav_data.cli.main import main as data_main
from objnav_data.env import EnvConfig, make_env
from objnav_data.env.policies import RandomPolicy
from objnav_data.env.vector import make_vector_env
from objnav_data.errors import ObjnavError
from objnav_data.recording import frame_ring
from objnav_data.recording.lock import writer_of
from objnav_data.recording.reader import Recording, read_episode
from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from objnav_train.training_recorder import TrainingRecorder

SIZE = 32


def record_random(out: Path, writer: str, n: int = 6, size: int = SIZE, depth: bool = False,
                  policy_out: bool = True) -> None:
    env = make_env(split="val", procedural_scenes=2, episodes_per_scene=6, width=size, height=size, depth=depth,
                   order="sequential", reward="explore-till-seen-count", max_steps=12)
    w = RecordingWriter(out, RecorderOptions(writer=writer, flush_every=2), meta={"test": True})
    for k in range(n):
        policy = RandomPolicy(k)
        obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
        ep = w.begin(info["episode_start"], obs, info["record"], policy="random", seq=k)
        done = False
        while not done:
            a = policy(env)
            obs, _, term, trunc, info = env.step(a)
            done = ep.step(a, obs, info["record"], info.get("episode_end"),
                           policy_out={"log_prob": -0.25 * k} if policy_out else None)
        w.finished(ep)
    w.close()
    env.close()


def record_from_script(script: Path, out: Path) -> subprocess.CompletedProcess:
    """`record_random` with the process writer, run by a script of no main guard at `script`
    (its folder first on its path, as Python puts it); prints 'done' at the end."""
    script.write_text(f"import sys; sys.path.insert(1, {str(Path(__file__).parent)!r})\n"
                      "from test_writer_process import record_random\n"
                      f"record_random(__import__('pathlib').Path({str(out)!r}), 'process', n=2)\n"
                      "print('done')\n")
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)


def ids(out: Path) -> list[str]:
    return sorted(e.record_id for e in Recording(out).episodes(frames=False))


@pytest.mark.parametrize("size, ring, depth", [(SIZE, None, False), (64, 40_000, False), (64, 50_000, True),
                                               (64, 20_000, True)])
def test_same_files_as_the_inline_writer(tmp_path, monkeypatch, size, ring, depth):
    """At 32x32 the frames travel in the messages; at 64x64 through the shared ring, here one of
    three frames, so the recorder waits for the child again and again and the ring laps; with
    depth (16 kB) beside each frame (12 kB) in a ring of 50 kB, two arrays a message; in one of
    20 kB, where a step's two would not fit together, they go down the pipe (no wait for room that
    could never come)."""
    if ring:
        monkeypatch.setattr(frame_ring, "CAPACITY", ring)
    record_random(tmp_path / "process", "process", size=size, depth=depth)
    record_random(tmp_path / "inline", "inline", size=size, depth=depth)
    # every decoded value but the wall-clock log times (tests/behaviour_digest.py)
    assert len(ids(tmp_path / "process")) == 6
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "inline")
    sizes = Recording(tmp_path / "process").index.column("bytes").to_pylist()
    assert sizes == [os.path.getsize(tmp_path / "process" / "episodes" / f"{rid}.mcap")
                     for rid in ids(tmp_path / "process")]
    assert data_main(["verify", str(tmp_path / "process")]) == 0
    assert writer_of(tmp_path / "process") is None  # the child held the lock too, and let it go


class CountingHandoff:
    """`writer_process.HANDOFF` (the C hand-off) with its packed steps' ends and begins' episodes noted."""

    def __init__(self, real, steps: list, begun: list) -> None:
        self.real, self.steps, self.begun = real, steps, begun

    def step(self, *a):
        done = self.real.step(*a)
        if done:
            self.steps.append(a[6])
        return done

    def begin(self, *a):
        done = self.real.begin(*a)
        if done:
            self.begun.append(a[2])
        return done


def count_packed(monkeypatch, compiled: bool = True) -> tuple[list, list, list, list]:
    """Lists that note each packed step's end bytes and each packed begin's episode number, by the
    Python path (`step_log.LogWriter`) and by the C hand-off (where built; none if not `compiled`)."""
    from objnav_data.recording import step_log, writer_process

    packed, begun, in_c, begun_in_c = [], [], [], []
    step, begin = step_log.LogWriter.step, step_log.LogWriter.begin
    monkeypatch.setattr(step_log.LogWriter, "step", lambda self, *a: (packed.append(a[-1]), step(self, *a))[1])
    monkeypatch.setattr(step_log.LogWriter, "begin", lambda self, *a: (begun.append(a[0]), begin(self, *a))[1])
    monkeypatch.setattr(writer_process, "HANDOFF", CountingHandoff(writer_process.HANDOFF, in_c, begun_in_c)
                        if compiled and writer_process.HANDOFF is not None else None)
    return packed, begun, in_c, begun_in_c


@pytest.mark.parametrize("size, depth, compiled", [(SIZE, False, False), (SIZE, False, True), (64, True, True)])
def test_steps_packed_into_the_log_write_what_the_inline_writer_writes(tmp_path, monkeypatch, size, depth, compiled):
    """Without policy outputs a single env's begins and steps, ends included, go packed into the
    shared log (`step_log`), not pickled: the files decode to the inline writer's, every field of
    every step, frames and depth. Packed by the C hand-off where it is built and the frames are rgb
    alone (`compiled`), else by the Python path."""
    from objnav_data.recording import step_log, writer_process

    if compiled and writer_process.HANDOFF is None:
        pytest.skip("the C hand-off is not built here (x86-64 only)")
    packed, begun, in_c, begun_in_c = count_packed(monkeypatch, compiled)
    record_random(tmp_path / "process", "process", size=size, depth=depth, policy_out=False)
    assert (in_c, begun_in_c) == ([], []) if depth or not compiled else (packed, begun) == ([], [])
    packed, begun = packed + in_c, begun + begun_in_c
    record_random(tmp_path / "inline", "inline", size=size, depth=depth, policy_out=False)
    steps = Recording(tmp_path / "inline").index.column("steps").to_pylist()
    assert len(packed) == (sum(steps) if step_log.ORDERED else 0)
    assert sum(bool(end) for end in packed) == (len(steps) if step_log.ORDERED else 0)  # each episode's end
    assert all(end[0] == 0 for end in packed if end)  # coded (`step_log.END`), not pickled
    assert begun == (list(range(len(steps))) if step_log.ORDERED else [])
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "inline")
    assert data_main(["verify", str(tmp_path / "process")]) == 0


def test_numpy_numbers_in_the_records_reach_the_file_as_the_inline_writer_writes_them(tmp_path, monkeypatch):
    """An episode whose records hold numpy numbers (a dataset's, a reward's) goes packed as any: the
    files are the inline writer's."""
    import dataclasses

    from objnav_data.env import objectnav_env

    real_reset, real_end = objectnav_env.ObjectNavEnv.reset, objectnav_env.EpisodeEnd

    def reset(self, **kw):
        obs, info = real_reset(self, **kw)
        start = info["episode_start"]
        start.episode = dataclasses.replace(start.episode,
                                            initial_orientation=np.float64(start.episode.initial_orientation))
        return obs, info
    monkeypatch.setattr(objectnav_env.ObjectNavEnv, "reset", reset)
    monkeypatch.setattr(objectnav_env, "EpisodeEnd", lambda **kw: real_end(**{**kw, "spl": np.float32(kw["spl"])}))
    record_random(tmp_path / "process", "process", policy_out=False)
    record_random(tmp_path / "inline", "inline", policy_out=False)
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "inline")


def test_an_end_too_long_for_its_slot_goes_pickled(tmp_path, monkeypatch):
    """An EpisodeEnd whose fields do not fit after its step in the slot (a long `ended_by`) goes in a
    pickled message; the files are the inline writer's."""
    from objnav_data.env import objectnav_env
    from objnav_data.recording import step_log

    real_end = objectnav_env.EpisodeEnd
    monkeypatch.setattr(objectnav_env, "EpisodeEnd", lambda **kw: real_end(**{**kw, "ended_by": kw["ended_by"] * 20}))
    python, _, in_c, _ = count_packed(monkeypatch)
    record_random(tmp_path / "process", "process", policy_out=False)
    record_random(tmp_path / "inline", "inline", policy_out=False)
    ends = python + in_c  # each packed step's end bytes, whichever path packed it
    assert ends and not any(ends) if step_log.ORDERED else not ends
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "inline")


def test_an_end_with_names_other_than_the_envs_goes_pickled_in_its_slot(tmp_path, monkeypatch):
    """An EpisodeEnd's difficulty and ended_by go coded in its step's slot when they are the env's
    names; another name (a dataset's own difficulty) and a NaN path length go pickled there
    instead, and the files are the inline writer's."""
    from objnav_data.env import objectnav_env
    from objnav_data.recording import step_log

    real_end = objectnav_env.EpisodeEnd
    odd = {"difficulty": "very hard", "shortest_path_length": float("nan")}
    monkeypatch.setattr(objectnav_env, "EpisodeEnd", lambda **kw: real_end(**{**kw, **odd}))
    python, _, in_c, _ = count_packed(monkeypatch)
    record_random(tmp_path / "process", "process", policy_out=False)
    record_random(tmp_path / "inline", "inline", policy_out=False)
    ends = python + in_c  # each packed step's end bytes, whichever path packed it
    if step_log.ORDERED:
        assert [end[0] for end in ends if end] == [0x80] * 6  # pickle's PROTO opcode, one end an episode
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "inline")
    summaries = [e.summary for e in Recording(tmp_path / "process").episodes(frames=False)]
    assert all(s["shortest_path_length"] != s["shortest_path_length"] for s in summaries), summaries[0]  # NaN


def test_a_frame_larger_than_the_ring_and_the_pipes_buffer_goes_whole(tmp_path, monkeypatch):
    """640x640 frames (1.2 MB) with a ring of 100 kB: each step is pickled whole and goes down the
    pipe, more than its 1 MB buffer holds, while the child reads it; the files are the inline
    writer's."""
    monkeypatch.setattr(frame_ring, "CAPACITY", 100_000)
    for writer in ("process", "inline"):
        record_random(tmp_path / writer, writer, n=2, size=640)
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "inline")


def record_vector(out: Path, writer: str, steps: int = 20, size: int = SIZE) -> None:
    """A vector env's rollouts through `TrainingRecorder` (one `step_all` a vector step)."""
    envs = make_vector_env(EnvConfig(width=size, height=size, procedural_scenes=2, episodes_per_scene=6,
                                     max_steps=6), 4)
    rng = np.random.default_rng(0)
    obs, infos = envs.reset(seed=[0, 1, 2, 3])
    rec = TrainingRecorder(str(out), {"test": True}, writer)
    rec.start(obs, infos)
    for _ in range(steps):
        actions = rng.integers(0, 6, 4)
        probs = rng.dirichlet(np.ones(6), 4).astype(np.float32)
        obs, _, term, trunc, infos = envs.step(actions)
        rec.step(actions, obs, term, trunc, infos, probs, rng.normal(size=(4, 1)).astype(np.float32),
                 np.log(probs[np.arange(4), actions]), {"intrinsic_reward": rng.random(4)})
    rec.close()
    envs.close()


@pytest.mark.parametrize("size, ring", [(SIZE, None), (64, 250_000), (64, 120_000)])
def test_a_vector_step_as_one_message_writes_what_each_episode_would(tmp_path, monkeypatch, size, ring):
    """The env's (4, 64, 64, 3) frames of a step (49 kB) through a ring of 250 kB, and row by row
    through one of 120 kB, where they are over a quarter of it: the env reuses its buffer, so what
    the child writes must be what each step showed."""
    if ring:
        monkeypatch.setattr(frame_ring, "CAPACITY", ring)
    record_vector(tmp_path / "process", "process", size=size)
    record_vector(tmp_path / "thread", "thread", size=size)
    assert len(ids(tmp_path / "process")) >= 8
    assert recording_digest(tmp_path / "process") == recording_digest(tmp_path / "thread")
    # the 4 envs' episodes in flight at the end: ended as truncated episodes by either writer
    for side in ("process", "thread"):
        assert not list((tmp_path / side / "episodes").glob(".*.part"))
        rows = Recording(tmp_path / side).index.to_pylist()
        assert sum(r["ended_by"] == "truncated" for r in rows) == 4, side
    # the policy's outputs arrived per env: the intrinsic reward of each step is in its file
    assert all(np.isfinite(e.steps["r_intrinsic"][:-1]).all() for e in Recording(tmp_path / "process").episodes())


def test_an_error_in_the_child_is_raised_in_the_caller(tmp_path):
    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=4, width=SIZE, height=SIZE, max_steps=5)
    w = RecordingWriter(tmp_path / "rec", RecorderOptions(writer="process"), meta={"test": True})
    obs, info = env.reset(seed=0)
    ep = w.begin(info["episode_start"], obs, info["record"], policy="random")
    w.drain()
    shutil.rmtree(tmp_path / "rec" / "episodes")  # the child's next file cannot be made
    with pytest.raises((OSError, ObjnavError)):
        for _ in range(200):
            obs, _, term, trunc, info = env.step(0)
            if ep.step(0, obs, info["record"], info.get("episode_end")):
                w.finished(ep)
                obs, info = env.reset()
                ep = w.begin(info["episode_start"], obs, info["record"], policy="random")
        w.drain()
    with pytest.raises(ObjnavError, match="cannot be written"):
        w.drain()  # the recorder's own message for a file it could not write
    w.shutdown()
    env.close()


def test_a_dead_child_is_one_clear_error(tmp_path):
    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=4, width=SIZE, height=SIZE)
    w = RecordingWriter(tmp_path / "rec", RecorderOptions(writer="process"), meta={"test": True})
    obs, info = env.reset(seed=0)
    ep = w.begin(info["episode_start"], obs, info["record"], policy="random")
    w.drain()
    w._process._proc.kill()
    w._process._proc.wait()
    with pytest.raises(ObjnavError, match="writer process ended unexpectedly"):
        for _ in range(100):
            obs, _, term, trunc, info = env.step(1)
            ep.step(1, obs, info["record"], info.get("episode_end"))
        w.drain()
    w.shutdown()
    env.close()


@pytest.mark.parametrize("size", [SIZE, 64])
def test_sigkill_of_the_recorder_keeps_every_finished_episode(tmp_path, size):
    """The recording process killed: the child writes what the pipe holds (its frames in the
    shared ring at 64x64), leaves the episode in flight a `.part`, and holds the writer lock until
    it is done; repair then ends the cut one."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "objnav_data.cli.record", "--out", str(out), "--episodes", "60", "--size", str(size),
           "--policy", "expert", "--num-scenes", "1", "--flush-every", "2", "--writer", "process"]
    kill_when(cmd, lambda: (out / "episodes").exists() and len(list((out / "episodes").glob("*.mcap"))) >= 3,
              timeout=120, poll=0.005)
    deadline = time.time() + 30
    while writer_of(out) is not None and time.time() < deadline:  # the child finishing what it was handed
        time.sleep(0.01)
    assert writer_of(out) is None
    complete = sorted((out / "episodes").glob("*.mcap"))
    assert len(complete) >= 3
    for p in complete:
        assert not read_episode(p, frames=False).truncated
    assert data_main(["repair", str(out)]) == 0
    assert data_main(["verify", str(out)]) == 0
    assert Recording(out).index.num_rows >= len(complete)


def test_close_returns_once_the_child_has_closed_every_file(tmp_path):
    """The recorder's close waits for the child's word that its files are closed, not for its exit
    (an interpreter's teardown): by then the finished episodes are whole and indexed, the one in
    flight is a `.part` file with the steps the inline writer leaves, and the recording is free for
    another writer; the child still ends, and is reaped."""
    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=4, width=SIZE, height=SIZE, max_steps=4)
    procs = {}
    for writer in ("inline", "process"):
        w = RecordingWriter(tmp_path / writer, RecorderOptions(writer=writer, flush_every=1), meta={"test": True})
        for k in range(3):
            obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
            ep = w.begin(info["episode_start"], obs, info["record"], policy="random", seq=k)
            for _ in range(4 if k < 2 else 2):  # the last episode cut after two steps
                obs, _, term, trunc, info = env.step(1)
                ep.step(1, obs, info["record"], info.get("episode_end"))
            if k < 2:
                w.finished(ep)
        if writer == "inline":
            ep.abort()  # what the process writer's close does with an episode in flight
        else:
            procs[writer] = w._process._proc
            assert list(w._process._episodes) == [ep.record_id]  # the finished ones are not kept
        w.close()
    episodes = tmp_path / "process" / "episodes"
    whole, parts = sorted(episodes.glob("*.mcap")), sorted(episodes.glob(".*.part"))
    assert len(whole) == 2 and all(not read_episode(p, frames=False).truncated for p in whole)
    inline_part = next((tmp_path / "inline" / "episodes").glob(".*.part"))
    assert len(parts) == 1 and len(read_episode(parts[0], frames=False).steps["step"]) == 2
    ours, theirs = read_episode(parts[0]), read_episode(inline_part)
    assert np.array_equal(ours.frames, theirs.frames) and ours.metadata == theirs.metadata
    assert all(np.array_equal(ours.steps[k], theirs.steps[k]) for k in theirs.steps if k != "log_time_ns")
    index = Recording(tmp_path / "process").index
    assert index.num_rows == Recording(tmp_path / "inline").index.num_rows >= 2
    assert writer_of(tmp_path / "process") is None
    RecordingWriter(tmp_path / "process", RecorderOptions(writer="process"), meta={"test": True}).release()
    assert procs["process"].wait(timeout=30) == 0
    env.close()


def test_the_child_runs_from_a_script_without_a_main_guard(tmp_path):
    """The child is a fresh interpreter on its own module: a caller's unguarded script is not
    imported again (as multiprocessing's spawn would)."""
    out = record_from_script(tmp_path / "unguarded.py", tmp_path / "rec")
    assert out.returncode == 0 and out.stdout.count("done") == 1, out.stderr
    assert data_main(["verify", str(tmp_path / "rec")]) == 0


def test_a_sync_answered_while_sending_still_counts(tmp_path):
    """The child can answer a sync before the sender is back from publishing it (here made certain
    by a pause after each message); that answer, taken in before the join looks for it, must still
    end the join instead of leaving it waiting for another."""
    import threading

    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=4, width=SIZE, height=SIZE, max_steps=3)
    w = RecordingWriter(tmp_path / "rec", RecorderOptions(writer="process"), meta={"test": True})
    obs, info = env.reset(seed=0)
    ep = w.begin(info["episode_start"], obs, info["record"], policy="random", seq=0)
    w.drain()  # the child is up
    process = w._process
    publish = process._publish
    early = []  # per sync: answered before the join looked for it

    def slow_publish(message) -> None:
        publish(message)
        time.sleep(0.05)
        if message == ("sync",):
            early.append(process._ring.replies > process._heard)

    process._publish = slow_publish

    def work() -> None:
        nonlocal ep, obs, info
        for k in range(5):
            done = False
            while not done:
                obs, _, term, trunc, info = env.step(1)
                done = ep.step(1, obs, info["record"], info.get("episode_end"))
                w.drain()
            w.finished(ep)
            obs, info = env.reset(seed=k + 1)
            ep = w.begin(info["episode_start"], obs, info["record"], policy="random", seq=k + 1)

    t = threading.Thread(target=work, daemon=True)
    t.start()
    t.join(60)
    assert not t.is_alive(), "a join waited for an answer it had already read"
    assert len(early) >= 10 and all(early)
    w.close()
    rows = Recording(tmp_path / "rec").index.to_pylist()
    done = [r for r in rows if r["status"] == "complete"]
    assert len(done) == 5 and all(r["bytes"] > 0 for r in done)
    env.close()


def test_the_child_writes_the_index_after_the_files_of_its_rows(tmp_path, monkeypatch):
    """With a writer process the child writes the periodic index, once the files of its rows are
    whole (each row with its file's size), and the final one at the close: the stepping side
    builds no Arrow table and writes no parquet (that cost a recording of short 224x224 episodes
    ~5 us a step)."""
    import pyarrow.parquet as pq

    from objnav_data.recording import schema

    monkeypatch.setattr(schema.IndexFile, "write", lambda self: pytest.fail("the stepping side wrote the index"))
    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=8, width=64, height=64, max_steps=6,
                   order="sequential")
    out = tmp_path / "rec"
    w = RecordingWriter(out, RecorderOptions(writer="process"), meta={"test": True}, index_every=2)
    finished = []
    for k in range(10):
        obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
        ep = w.begin(info["episode_start"], obs, info["record"], policy="random", seq=k)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(k % 3)
            done = ep.step(k % 3, obs, info["record"], info.get("episode_end"))
        finished.append(w.finished(ep)["record_id"])
        if k % 2 == 1:
            w.drain()  # what the child was handed is done: the index of every second episode among it
            rows = pq.read_table(out / "index.parquet").to_pylist()
            assert [r["record_id"] for r in rows] == finished
            assert all((out / r["file"]).stat().st_size == r["bytes"] for r in rows)
    assert w.close() == out / "index.parquet"
    rows = Recording(out).index.to_pylist()
    assert len(rows) == 10 and all((out / r["file"]).stat().st_size == r["bytes"] for r in rows)
    assert w.bytes == sum(r["bytes"] for r in rows)
    env.close()


def test_a_long_recording_without_drains_keeps_only_the_rows_whose_sizes_are_not_in(tmp_path):
    """A training run's `--record` never drains until its end: at each periodic index the writer
    lets go of the finished episodes whose file sizes the child has reported (it kept one entry an
    episode for ever)."""
    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=8, width=32, height=32, max_steps=4,
                   order="sequential")
    w = RecordingWriter(tmp_path / "rec", RecorderOptions(writer="process"), index_every=4)
    rows = []
    for k in range(12):
        obs, info = env.reset(options={"episode_index": k % 8, "noise_seed": k})
        ep = w.begin(info["episode_start"], obs, info["record"], policy="random", seq=k)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(k % 3)
            done = ep.step(k % 3, obs, info["record"], info.get("episode_end"))
        if k == 11:
            w._process.join()  # every size reported: the index at this 12th episode lets go of all
        rows.append(w.finished(ep))
    assert w._writing == []
    assert all(r["bytes"] == (tmp_path / "rec" / r["file"]).stat().st_size for r in rows)
    w.close()
    env.close()


def test_a_module_beside_the_callers_script_cannot_shadow_the_childs_standard_library(tmp_path):
    """A project's own `types.py` next to its script is first on that script's path; the child,
    started from it, still imports the standard library's."""
    (tmp_path / "types.py").write_text("raise ImportError('the project types.py, not the standard library')\n")
    out = record_from_script(tmp_path / "record.py", tmp_path / "rec")
    assert out.returncode == 0 and out.stdout.count("done") == 1, out.stderr
    assert len(ids(tmp_path / "rec")) == 2
