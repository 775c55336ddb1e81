"""Recording cost, in the regimes training meets, with Minari's DataCollector in the same run.

Run: .venv/bin/python bench/record_speed.py [--rounds 3] [--wander 4] [--long 12] [--short 200]

For 224x224 and 64x64 frames, the regimes the issue measured (#18): long episodes (random moves,
turns and looks that never Stop: 500 steps each, the step limit; an agent that has not learnt to
stop yet) and short ones (a random policy, ~5 steps: most episodes early in training), and between
them the expert's (~30 steps), the same env, actions and reset seeds:
- overhead of `RecordingWriter` (raw frames, CRCs on; inline: chunks uncompressed and zstd; on the
  writer thread: zstd, lz4 and uncompressed; in the writer process, started before its timing:
  zstd) and of Minari's `DataCollector` (Arrow storage; its dataset written at the end
  included; `minari[create]` is installed on demand) over the bare env loop, in %: each timed
  right after a bare run, the median of `--rounds` such pairs (this VM's speed moves by a third
  within minutes, so a bare time taken once per round can be far from its neighbours');
- reading back: steps/s decoded (frames and scalars) by the project's reader and by Minari;
- the default writer's (the thread's) and the writer process's overhead on short episodes in a
  recording of 200 and of 1,000 episodes, the child's start included (what a recording pays once
  against what each episode pays);
- size and cost per step of the frame codecs and chunk compressions (raw/none, raw/zstd, raw/lz4,
  png, jpeg), for choosing the default, and of zstd's levels 1 (the writer's) and 3;
- the writer's own work per step at 224x224 (raw frames, inline, on steps collected in memory
  first, so no env runs in the timing): what a writer off the stepping thread must fit beside the
  env's step on the second core;
- the writer process's overhead with two envs in lockstep (224x224 and 64x64, each regime): the
  same episode reset on two identical envs, then stepped by turns on the bare one and the recorded
  one, the turn's order alternating, from cold frame caches, the sums of each side compared, a
  fresh recording each round (its close included). The sides of a pair are a step apart, not
  seconds (pairs of runs) or an episode (episodes interleaved, the estimator before it), so the
  weather moves them alike. The child's work on the other core overlaps the bare env's steps too,
  and whatever slows an env beside the recorder (the frame's copy, the child reading the ring)
  slows the bare one as much: it sees the recorder's calls, not the rest; not for the writer
  thread, whose Python shares the GIL with the bare env;
- the writer process as one env loop sees it (224x224 and 64x64; long and short episodes): a bare
  run and a recorded one, their order alternating, the recorded run's time split into the
  recorder's calls and the env's own steps and resets (which the recorder slows by a few percent:
  bench/README.md, 2026-12-24 evening), and the calls one by one (a begin, a step, a finish, in us;
  the close, once a recording, in ms);
- the same at a finer grain (`chunks`): one env loop, bare and recorded by turns a few episodes at
  a time (20 random-policy episodes, ~30 ms; one 500-step episode), each recorded chunk against
  the bare chunks either side, so that this VM's swings (single pairs of runs -29% to +105%)
  move both sides alike: four runs of it agreed within 1.5 points where 12 pairs of runs did not
  within 7 (bench/README.md, 2026-12-24, late night); the close not included;
- the writer process's packed hand-off in C against its Python path (`handoff_paths`): `chunks`
  with each, alternated;
- where the writer thread's overhead comes from (224x224): the hand-off alone, the writer's Python
  without its syscalls, and all of it, each paired with a bare run; and all of it with the two
  things changed in commit 4bde69d: the hand-off through a `queue.Queue` (now a deque the thread
  polls) and the render's ray walk letting the GIL go (now kept: `render.cast_rays`).
Prints, never asserts. Target: overhead under 10% at 224x224 raw in the long and the short regime.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import queue
import shutil
import statistics
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from objnav_data.env import make_env
from objnav_data.env.policies import ExpertPolicy, RandomPolicy
from objnav_data.recording.reader import Recording
from objnav_data.recording.mcap_write import McapWriter
from objnav_data.recording.episode_writer import index_row
from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from objnav_data.recording import writer_process, writer_thread
from objnav_data.recording.writer_thread import BackgroundEpisode, WriterThread
from on_demand import have  # bench/, the script's directory
from machine import describe  # bench/, as on_demand
from arg_types import positive_int  # bench/, the script's directory


def _pct_median(values) -> float:
    """The median of ratios, in percent."""
    return 100 * statistics.median(values)


def loop(env, n: int, policy: str, writer: RecordingWriter | None = None, seq0: int = 0) -> int:
    """`n` episodes, each side alike: from cold frame caches, as every side replays the same poses."""
    env.controller.clear_frame_cache()
    return sum(episode(env, k, policy, writer, seq0 + k) for k in range(n))


class Wander:
    """Random moves, turns and looks, never Stop: its episodes run to the step limit (500)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, env) -> int:
        names = env.unwrapped.action_names
        return int(self.rng.integers(len(names) - 1))  # Stop is the last action


def make_policy(policy: str, k: int):
    """Episode `k`'s policy of the regime named: expert, random or wander."""
    return ExpertPolicy() if policy == "expert" else RandomPolicy(k) if policy == "random" else Wander(k)


def episode(env, k: int, policy: str, writer: RecordingWriter | None, seq: int) -> int:
    """Episode `k` with the policy named, recorded by `writer` (None: bare); its steps."""
    pi = make_policy(policy, k)
    obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
    ep = writer.begin(info["episode_start"], obs, info["record"], policy=policy, seq=seq) if writer else None
    steps, done = 0, False
    while not done:
        a = pi(env)
        obs, _, term, trunc, info = env.step(a)
        steps += 1
        if ep is not None:
            ep.step(a, obs, info["record"], info.get("episode_end"))
        done = term or trunc
    if writer is not None:
        writer.finished(ep)
    return steps


def minari_loop(env, n: int, policy: str, root: Path, tag: str) -> None:
    import minari

    collector = minari.DataCollector(env, record_infos=False, data_format="arrow")
    for k in range(n):
        pi = make_policy(policy, k)
        collector.reset(options={"episode_index": k, "noise_seed": k})
        done = False
        while not done:
            _, _, term, trunc, _ = collector.step(pi(env))
            done = term or trunc
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        collector.create_dataset(f"bench/{tag}-v0", algorithm_name=policy, author="bench")


def timed(fn) -> float:
    """Seconds `fn` takes, started with no dirty pages left by an earlier side: the kernel writing
    back a previous run's 150 MB of uncompressed frames would land in the timing of the next."""
    os.sync()
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def regime(size: int, policy: str, n: int, rounds: int, tmp: Path) -> None:
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=size, height=size,
                   order="sequential")
    steps = loop(env, n, policy)  # warm-up, and the step count
    modes = {"none": RecorderOptions("raw", compression="none", writer="inline"),
             "zstd": RecorderOptions("raw", compression="zstd", writer="inline"),
             "zstd+thread": RecorderOptions("raw", compression="zstd", writer="thread"),
             "lz4+thread": RecorderOptions("raw", compression="lz4", writer="thread"),
             "none+thread": RecorderOptions("raw", compression="none", writer="thread"),
             "zstd+process": RecorderOptions("raw", compression="zstd", writer="process")}
    ratios: dict[str, list[float]] = {**{m: [] for m in modes}, "minari": []}
    bares = []
    for r in range(rounds):  # each side right after a bare run of its own: the pair sees the same machine weather
        for mode, options in modes.items():
            bares.append(timed(lambda: loop(env, n, policy)))
            w = RecordingWriter(tmp / f"{size}{policy}{mode}{r}", options)
            if options.writer == "process":  # its child started first: a recording pays that ~1.5 s once
                loop(env, 3, policy, w, seq0=n)
                w.drain()
            ratios[mode].append(timed(lambda: (loop(env, n, policy, w), w.close())) / bares[-1])
        bares.append(timed(lambda: loop(env, n, policy)))
        ratios["minari"].append(timed(lambda: minari_loop(env, n, policy, tmp / "minari", f"{size}{policy}{r}"))
                                / bares[-1])
    bare = statistics.median(bares)
    over = {k: 100 * (statistics.median(v) - 1) for k, v in ratios.items()}
    print(f"{size}x{size} {policy:<6} ({n} episodes, {steps} steps, {steps / n:.0f} per episode): bare "
          f"{bare / steps * 1e6:.0f} us/step; recorded raw frames, inline: chunks uncompressed {over['none']:+.0f}%, "
          f"zstd {over['zstd']:+.0f}%; writer thread: zstd {over['zstd+thread']:+.0f}%, lz4 {over['lz4+thread']:+.0f}%, "
          f"uncompressed {over['none+thread']:+.0f}%; writer process: zstd {over['zstd+process']:+.0f}%; "
          f"Minari DataCollector (arrow) {over['minari']:+.0f}%  "
          f"(median of {rounds} pairs)")
    # reading back, both
    import minari

    rec = Recording(tmp / f"{size}{policy}zstd0")
    ours = min(timed(lambda: sum(len(ep.steps["step"]) for ep in rec.episodes())) for _ in range(rounds))
    os.environ["MINARI_DATASETS_PATH"] = str(tmp / "minari")
    ds = minari.load_dataset(f"bench/{size}{policy}0-v0")
    theirs = min(timed(lambda: sum(len(ep.actions) + 1 for ep in ds.iterate_episodes())) for _ in range(rounds))
    n_read = sum(len(ep.steps["step"]) for ep in rec.episodes(frames=False))
    print(f"    read back: objnav reader {n_read / ours:,.0f} steps/s, Minari {n_read / theirs:,.0f} steps/s")
    env.close()


class Side:
    """One env stepped by `lockstep` or `pairs_split`: an episode reset, then stepped one action at a
    time, recorded by `writer` (None: bare); the env's time (policy, steps, resets) and each kind of
    the recorder's calls (begin, step, finished; close, by `alone`) summed apart."""

    def __init__(self, env, writer: RecordingWriter | None, seq0: int = 0) -> None:
        self.env, self.writer, self.env_s, self.seq0 = env, writer, 0.0, seq0
        self.calls = dict.fromkeys(("begin", "step", "finished", "close"), 0.0)  # the recorder's, in seconds
        self.episodes = self.steps = 0

    @property
    def recorder_s(self) -> float:
        return sum(self.calls.values())

    @property
    def seconds(self) -> float:
        return self.env_s + self.recorder_s

    def reset(self, k: int, policy: str) -> None:
        t0 = time.perf_counter()
        self.pi, self.done = make_policy(policy, k), False
        obs, info = self.env.reset(options={"episode_index": k, "noise_seed": k})
        t1 = time.perf_counter()
        if self.writer is not None:
            self.ep = self.writer.begin(info["episode_start"], obs, info["record"], policy=policy, seq=self.seq0 + k)
        self.env_s += t1 - t0
        self.calls["begin"] += time.perf_counter() - t1
        self.episodes += 1

    def step(self) -> int:
        t0 = time.perf_counter()
        a = self.pi(self.env)
        obs, _, term, trunc, info = self.env.step(a)
        self.done = term or trunc
        t1 = time.perf_counter()
        if self.writer is not None:
            self.ep.step(a, obs, info["record"], info.get("episode_end"))
        t2 = time.perf_counter()
        if self.writer is not None and self.done:
            self.writer.finished(self.ep)
        self.env_s += t1 - t0
        self.calls["step"] += t2 - t1
        self.calls["finished"] += time.perf_counter() - t2
        self.steps += 1
        return a


def lockstep(size: int, policy: str, n: int, rounds: int, tmp: Path) -> None:
    """The writer process's overhead with two identical envs in lockstep: each episode reset on both,
    then stepped on one (bare) and the other (recorded) by turns, the turn's order alternating; the
    sides' sums compared, the close of a fresh recording each round included."""
    scenes, per_scene = 4, 60
    envs = [make_env(split="val", procedural_scenes=scenes, episodes_per_scene=per_scene, width=size, height=size,
                     order="sequential") for _ in range(2)]
    for env in envs:  # warm-up: every scene built, the kernels compiled
        loop(env, 1, policy)
        for k in range(0, scenes * per_scene, per_scene):
            env.reset(options={"episode_index": k})
    ratios, closes, steps = [], [], 0
    for r in range(rounds):
        w = RecordingWriter(tmp / f"lockstep{size}{policy}{r}", RecorderOptions("raw", compression="zstd",
                                                                              writer="process"))
        loop(envs[1], 3, policy, w, seq0=n)  # its child started first, as in `regime`
        w.drain()
        bare, recorded = Side(envs[0], None), Side(envs[1], w)
        steps = 0
        for k in range(n):
            for env in envs:
                env.controller.clear_frame_cache()
            pair = (bare, recorded) if k % 2 else (recorded, bare)
            for side in pair:
                side.reset(k, policy)
            while not bare.done:
                pair = pair[::-1]
                if pair[0].step() != pair[1].step() or bare.done != recorded.done:
                    raise RuntimeError("the two sides of the lockstep took different actions")
                steps += 1
        t0 = time.perf_counter()
        w.close()
        closing = time.perf_counter() - t0
        ratios.append((recorded.seconds + closing) / bare.seconds - 1)
        closes.append(closing / bare.seconds)
    print(f"  {size}x{size} {policy:<6} ({n} episodes, {steps / n:.0f} steps each): writer process, zstd "
          f"{100 * statistics.median(ratios):+.1f}%, of which the close (once a recording) "
          f"{100 * statistics.median(closes):.1f}%  (rounds {' '.join(f'{100 * x:+.1f}' for x in ratios)})")
    for env in envs:
        env.close()


def alone(env, policy: str, n: int, writer: RecordingWriter | None, seq0: int = 0, close: bool = True) -> Side:
    """`n` episodes in one env loop from cold frame caches, as a `Side` (the writer's close among the
    recorder's calls, unless `close` is False: the recording goes on)."""
    side = Side(env, writer, seq0)
    env.controller.clear_frame_cache()
    for k in range(n):
        side.reset(k, policy)
        while not side.done:
            side.step()
    if writer is not None and close:
        t0 = time.perf_counter()
        writer.close()
        side.calls["close"] += time.perf_counter() - t0
    return side


def pairs_split(size: int, policy: str, n: int, pairs: int, tmp: Path) -> None:
    """The writer process's overhead as one env loop sees it (a bare run and a recorded one, their
    order alternating), split into the recorder's calls and the env's own slowdown (its steps and
    resets, slower beside the recorder: the frame's copy and the child's reads share the caches).
    `lockstep` steps both sides in one loop, which shares that slowdown between them: it sees the
    recorder's calls only."""
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=60, width=size, height=size,
                   order="sequential")
    loop(env, n, policy)  # warm-up
    total, calls, slower, parts = [], [], [], []
    for r in range(pairs):
        w = RecordingWriter(tmp / f"split{size}{policy}{r}", RecorderOptions("raw", compression="zstd",
                                                                            writer="process"))
        loop(env, 3, policy, w, seq0=n)  # its child started first, as in `regime`
        w.drain()
        os.sync()
        if r % 2:
            recorded, bare = alone(env, policy, n, w), alone(env, policy, n, None)
        else:
            bare, recorded = alone(env, policy, n, None), alone(env, policy, n, w)
        total.append(recorded.seconds / bare.env_s - 1)
        calls.append(recorded.recorder_s / bare.env_s)
        slower.append(recorded.env_s / bare.env_s - 1)
        c = recorded.calls
        e = recorded.episodes
        parts.append((c["begin"] / e, c["step"] / recorded.steps, c["finished"] / e, c["close"], bare.env_s / e,
                      c["close"] / bare.env_s))
    print(f"  {size}x{size} {policy:<6} ({n} episodes): writer process, zstd {_pct_median(total):+.1f}%: the "
          f"recorder's calls {_pct_median(calls):+.1f}%, the env's own steps and resets {_pct_median(slower):+.1f}%  "
          f"(median of {pairs} pairs; pairs {' '.join(f'{100 * x:+.0f}' for x in total)})")
    begin, step, finished, close, bare_episode, closing = (statistics.median(v) for v in zip(*parts))
    print(f"    the calls: a begin {begin * 1e6:.0f} us, a step {step * 1e6:.1f} us, a finish {finished * 1e6:.0f} us, "
          f"the close {close * 1e3:.1f} ms a recording ({100 * closing:.1f}% of this one of {n} episodes); the bare "
          f"env {bare_episode * 1e6:.0f} us an episode (medians)")
    env.close()


def chunks(size: int, policy: str, n: int, rounds: int, tmp: Path) -> None:
    """The writer process's overhead in one env loop, bare and recorded by turns `n` episodes at a
    time (bare, recorded, bare: the same episodes, from cold frame caches), each recorded chunk
    against the mean of the bare ones either side, split as `pairs_split`'s: the pairs of runs, at
    a finer grain. One recording takes every recorded chunk; it is drained after each (untimed), so
    the child's backlog never runs beside a bare chunk: a recording pays it once, in its close
    (`pairs_split` and `lockstep` time that)."""
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=60, width=size, height=size,
                   order="sequential")
    loop(env, n, policy)  # warm-up
    w = RecordingWriter(tmp / f"chunks{size}{policy}", RecorderOptions("raw", compression="zstd", writer="process"))
    loop(env, 3, policy, w, seq0=rounds * n)  # its child started first, as in `regime`
    w.drain()

    total, calls, slower = [], [], []
    for r in range(rounds):
        before = alone(env, policy, n, None)
        recorded = alone(env, policy, n, w, seq0=r * n, close=False)
        w.drain()
        after = alone(env, policy, n, None)
        bare = (before.env_s + after.env_s) / 2
        total.append(recorded.seconds / bare - 1)
        calls.append(recorded.recorder_s / bare)
        slower.append(recorded.env_s / bare - 1)
    w.close()
    q = statistics.quantiles(total, n=4)
    print(f"  {size}x{size} {policy:<6} ({rounds} rounds of {n} episodes): writer process, zstd "
          f"{_pct_median(total):+.1f}% (quartiles {100 * q[0]:+.1f} {100 * q[2]:+.1f}): the recorder's calls "
          f"{_pct_median(calls):+.1f}%, the env's own steps and resets {_pct_median(slower):+.1f}%; the close not "
          f"included")
    env.close()


def handoff_paths(size: int, policy: str, n: int, rounds: int, repeats: int, tmp: Path) -> None:
    """The writer process's packed hand-off in C (`packed_handoff.c`) against its Python path, as
    `chunks` measures them, the two alternated `repeats` times: what the compiled part buys."""
    if writer_process.HANDOFF is None:
        print("  the C hand-off is not built here: nothing to compare")
        return
    built = writer_process.HANDOFF
    try:
        for r in range(repeats):
            for name, handoff in (("C", built), ("Python", None)):
                writer_process.HANDOFF = handoff
                print(f"  {name:<6}", end="", flush=True)
                chunks(size, policy, n, rounds, tmp / f"handoff{name}{r}")
    finally:
        writer_process.HANDOFF = built


def recording_length(size: int, lengths: tuple[int, ...], rounds: int, tmp: Path) -> None:
    """The default writer (the thread) and the writer process on random-policy episodes in
    recordings of several lengths: what a recording pays once (its close writes the index; first
    files, first compressor; the process's child starting, ~0.4 s) against what every episode pays
    (the periodic index included, every 100 episodes up to 1,000)."""
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=250, width=size, height=size,
                   order="sequential")
    loop(env, 50, "random")
    for writer in ("thread", "process"):
        line = []
        for n in lengths:
            ratios = []
            for r in range(rounds):
                bare = timed(lambda: loop(env, n, "random"))
                w = RecordingWriter(tmp / f"length{size}_{n}_{r}", RecorderOptions(writer=writer))
                ratios.append(timed(lambda: (loop(env, n, "random", w), w.close())) / bare - 1)
                shutil.rmtree(tmp / f"length{size}_{n}_{r}")
            line.append(f"{n} episodes {100 * (statistics.median(ratios)):+.0f}%")
        label = "default writer (zstd, thread)" if writer == RecorderOptions().writer else f"writer {writer} (zstd)"
        print(f"  {size}x{size} random, {label}: {', '.join(line)}  (median of {rounds} pairs)")
    env.close()


def codecs(tmp: Path) -> None:
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=224, height=224,
                   order="sequential")
    for codec, compression in (("raw", "none"), ("raw", "zstd"), ("raw", "lz4"), ("png", "none"), ("jpeg", "none")):
        w = RecordingWriter(tmp / f"c{codec}{compression}", RecorderOptions(codec, compression=compression))
        done: dict = {}
        dt = timed(lambda: (done.setdefault("steps", loop(env, 6, "expert", w)), w.close()))
        steps = done["steps"] + w.episodes  # each episode's file holds its final observation too
        rec = Recording(tmp / f"c{codec}{compression}")
        read = timed(lambda: sum(len(ep.steps["step"]) for ep in rec.episodes()))
        lossless = "lossless" if codec != "jpeg" else "lossy"
        print(f"  {codec:>4} frames, {compression:>4} chunks: {w.bytes / steps / 1e3:6.1f} kB/step, write "
              f"{dt / steps * 1e6:5.0f} us/step (env included), read {steps / read:7,.0f} steps/s ({lossless})")
    env.close()


def zstd_levels(n: int) -> None:
    """The chunk compression's level: size and time per step of zstd levels 1 (the writer's) and 3
    (zstd's default) on chunks of `flush_every` expert frames, median of 7 interleaved rounds."""
    import zstandard

    flush = RecorderOptions().flush_every
    for size in (224, 64):
        env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=size, height=size,
                       order="sequential")
        frames = [s[1]["rgb"] for ep in collect(env, n, "expert") for s in ep]
        env.close()
        chunks = [b"".join(f.tobytes() for f in frames[i:i + flush]) for i in range(0, len(frames), flush)]
        raw = sum(map(len, chunks))
        compressors = {level: zstandard.ZstdCompressor(level=level) for level in (1, 3)}
        t: dict = {level: [] for level in compressors}
        for _ in range(7):  # interleaved rounds, medians: this VM's speed moves between runs
            for level, c in compressors.items():
                t[level].append(timed(lambda: [c.compress(ch) for ch in chunks]))
        line = []
        for level, c in compressors.items():
            packed = sum(len(c.compress(ch)) for ch in chunks)
            line.append(f"level {level}: {raw / packed:4.1f}x smaller, "
                        f"{statistics.median(t[level]) / len(frames) * 1e6:4.0f} us/step")
        print(f"  {size}x{size}: {'; '.join(line)}")


def collect(env, n: int, policy: str) -> list:
    """`n` episodes' resets and steps as the writer takes them, frames copied."""
    episodes = []
    for k in range(n):
        pi = make_policy(policy, k)
        obs, info = env.reset(options={"episode_index": k, "noise_seed": k})
        ep = [(info["episode_start"], {key: np.array(v) for key, v in obs.items()}, info["record"])]
        done = False
        while not done:
            a = pi(env)
            obs, _, term, trunc, info = env.step(a)
            ep.append((a, {key: np.array(v) for key, v in obs.items()}, info["record"], info.get("episode_end")))
            done = term or trunc
        episodes.append(ep)
    return episodes


def replay(writer: RecordingWriter, episodes: list, policy: str) -> None:
    for k, ep in enumerate(episodes):
        start, obs, first = ep[0]
        e = writer.begin(start, obs, first, policy=policy, seq=k)
        for a, obs, rec, end in ep[1:]:
            e.step(a, obs, rec, end)
        writer.finished(e)
    writer.close()


def writer_work(n_long: int, n_short: int, rounds: int, tmp: Path) -> None:
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=224, height=224,
                   order="sequential")
    for policy, n in (("expert", n_long), ("random", n_short)):
        episodes = collect(env, n, policy)
        steps = sum(len(e) - 1 for e in episodes)
        t0 = time.perf_counter()
        loop(env, n, policy)
        bare = (time.perf_counter() - t0) / steps
        line = []
        for compression in ("zstd", "lz4", "none"):
            replay(RecordingWriter(tmp / f"w{policy}{compression}", RecorderOptions("raw", compression=compression,
                                                                                 writer="inline")),
                   episodes[:2], policy)  # warm-up: imports, the compressors' first tables
            t = [timed(lambda: replay(RecordingWriter(tmp / f"w{policy}{compression}{r}",
                                                      RecorderOptions("raw", compression=compression, writer="inline")),
                                      episodes, policy)) for r in range(rounds)]
            line.append(f"{compression} {statistics.median(t) / steps * 1e6:.0f}")
        print(f"  {policy:<6} ({steps / n:.0f} steps per episode): writer work {', '.join(line)} us/step; "
              f"the env's step {bare * 1e6:.0f} us")
    env.close()


class _NoEpisodeFile:
    """An episode writer that writes nothing: what the hand-off to the writer thread costs alone."""

    bytes = 0

    def step(self, *args, **kwargs) -> bool:
        return False


class _QueueThread(WriterThread):
    """The writer thread as it was before commit 4bde69d: a `queue.Queue` put per job and a blocking get
    (a futex wake per step), for the comparison with the deque the thread polls now."""

    def __init__(self, depth: int = writer_thread.DEPTH) -> None:
        self._q: queue.Queue = queue.Queue(depth)
        self._error = None
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            job = self._q.get()
            try:
                if job is None:
                    return
                if self._error is None:
                    job()
            except BaseException as exc:
                self._error = exc
            finally:
                self._q.task_done()

    def submit(self, job) -> None:
        self.check()
        self._q.put(job)

    def join(self) -> None:
        self._q.join()
        self.check()

    def close(self) -> None:
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()


@contextlib.contextmanager
def _without_syscalls():
    """McapWriter making every record but handing nothing to the kernel (no CRC, no writev)."""
    saved = McapWriter._write, McapWriter._write_chunk
    McapWriter._write = lambda self, parts, crc=True: None
    McapWriter._write_chunk = lambda self, pending, chunk: None
    try:
        yield
    finally:
        McapWriter._write, McapWriter._write_chunk = saved


@functools.lru_cache(maxsize=1)
def _ray_walk_releasing_the_gil():
    import numba

    from objnav_data.sim import render

    return numba.njit(error_model="numpy", nogil=True)(render.cast_rays.py_func)


@contextlib.contextmanager
def _ray_walk_without_gil():
    """The renderer's ray walk letting the GIL go, as it did before commit 4bde69d (`render.cast_rays`)."""
    from objnav_data.sim import render

    saved, render.cast_rays = render.cast_rays, _ray_walk_releasing_the_gil()
    try:
        yield
    finally:
        render.cast_rays = saved


# (what the writer thread does, its hand-off, the context it runs in)
SPLIT = {"hand-off only": ("nothing", WriterThread, contextlib.nullcontext),
         "hand-off only, queue.Queue": ("nothing", _QueueThread, contextlib.nullcontext),
         "no syscalls": ("all", WriterThread, _without_syscalls),
         "all": ("all", WriterThread, contextlib.nullcontext),
         "all, queue.Queue": ("all", _QueueThread, contextlib.nullcontext),
         "all, ray walk without the GIL": ("all", WriterThread, _ray_walk_without_gil)}


def overhead_split(n_long: int, n_short: int, pairs: int, tmp: Path) -> None:
    """Where the writer thread's overhead comes from at 224x224 (uncompressed chunks): the hand-off
    alone (episodes handed over, nothing made), the writer's Python without its syscalls, and all
    of it; then all of it with the hand-off of before (a `queue.Queue`) and with the render's ray
    walk letting the GIL go as it did. Each timed against the bare loop right before it, median of
    the pairs' ratios."""
    env = make_env(split="val", procedural_scenes=4, episodes_per_scene=24, width=224, height=224,
                   order="sequential")
    with _ray_walk_without_gil():
        loop(env, 1, "expert")  # compiled before any timing
    for policy, n in (("expert", n_long), ("random", n_short)):
        loop(env, n, policy)
        ratios: dict[str, list[float]] = {part: [] for part in SPLIT}
        for r in range(pairs):
            for part, (work, thread, context) in SPLIT.items():
                with context():
                    bare = timed(lambda: loop(env, n, policy))
                    w = RecordingWriter(tmp / f"split{policy}{part}{r}", RecorderOptions("raw", compression="none"))
                    w._thread = thread()
                    if work == "nothing":
                        w.begin = functools.partial(_handed_off, w)
                    t = timed(lambda: (loop(env, n, policy, w), w.drain(), w.shutdown()))
                ratios[part].append(t / bare - 1)
        print(f"  {policy:<6}: " + ", ".join(f"{part} {100 * statistics.median(v):+.0f}%" for part, v in ratios.items())
              + f"  (median of {pairs} pairs)")
    env.close()


def _handed_off(w: RecordingWriter, start, obs, first, policy: str, seq: int | None = None, seed: int = 0):
    return BackgroundEpisode(w._thread, "x", _NoEpisodeFile, functools.partial(index_row, "x", start, policy))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=positive_int, default=3)
    ap.add_argument("--wander", type=positive_int, default=4, help="500-step episodes per round (the long regime)")
    ap.add_argument("--long", type=positive_int, default=12, help="expert episodes per round")
    ap.add_argument("--short", type=positive_int, default=200, help="random-policy episodes per round")
    args = ap.parse_args()
    print(describe(), flush=True)
    print("the writer process's packed hand-off: " + ("C" if writer_process.HANDOFF is not None else
                                                       "Python (objnav_data/recording/packed_handoff.c not built)"))
    if not have("jax", "minari[create]"):  # Minari's DataCollector needs jax
        return
    tmp = Path(tempfile.mkdtemp(prefix="objnav-bench-"))
    try:
        for size in (224, 64):
            regime(size, "wander", args.wander, args.rounds, tmp)
            regime(size, "expert", args.long, args.rounds, tmp)
            regime(size, "random", args.short, args.rounds, tmp)
        print(f"the writer process, two envs in lockstep (median of {args.rounds + 2} rounds):")
        for size in (224, 64):
            lockstep(size, "wander", args.wander, args.rounds + 2, tmp)
            lockstep(size, "expert", args.long, args.rounds + 2, tmp)
            lockstep(size, "random", args.short, args.rounds + 2, tmp)
        print(f"the writer process in one env loop, a bare run and a recorded one (median of {4 * args.rounds} pairs):")
        for size in (224, 64):
            pairs_split(size, "wander", args.wander, 4 * args.rounds, tmp)
            pairs_split(size, "random", args.short, 4 * args.rounds, tmp)
        print("the writer process in one env loop, bare and recorded by turns a few episodes at a time (medians):")
        for size in (224, 64):
            chunks(size, "wander", 1, 15 * args.rounds, tmp)
            chunks(size, "random", 20, 100 * args.rounds, tmp)
        print("the packed hand-off in C against its Python path, as chunks measure them (alternated):")
        handoff_paths(224, "random", 20, 50 * args.rounds, 2, tmp)
        print("recordings of short episodes, by length:")
        recording_length(224, (200, 1000), args.rounds, tmp)
        print("codecs at 224x224 (expert episodes):")
        codecs(tmp)
        print(f"zstd levels, chunks of {RecorderOptions().flush_every} expert frames (median of 7):")
        zstd_levels(args.long)
        print("the writer's own work at 224x224, raw frames (median of rounds):")
        writer_work(args.long, args.short, args.rounds, tmp)
        print("where the writer thread's overhead comes from, 224x224, uncompressed chunks:")
        overhead_split(args.long // 2, args.short, 2 * args.rounds, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
