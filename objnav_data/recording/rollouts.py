"""Record rollouts of a scripted policy: the Python API behind `objnav-record`.

`record(RecordConfig(out=..., env=EnvConfig(...)))` runs `episodes` episodes in `workers` processes, each writing its
own episode files into one recording directory; the parent writes the index and
recording.json, and prints progress (episodes, steps/s) while they run.
"""

from __future__ import annotations

import multiprocessing as mp
import platform
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from objnav_data.dataset.episodes import default_dataset_dir
from objnav_data.env import EnvConfig, config_dict, env_config, episode_set_for, make_env
from objnav_data.env.policies import POLICIES
from objnav_data.errors import ObjnavError
from objnav_data.progress import ProgressLine
from objnav_data.ray_cluster import BACKENDS
from objnav_data.recording.episode_job import record_episode
from objnav_data.recording.schema import write_index
from objnav_data.recording.step_log import ORDERED
from objnav_data.recording.options import COMPRESSIONS, IMAGE_CODECS, WRITERS, RecorderOptions
from objnav_data.recording.writer import RecordingWriter
from objnav_data.typed_config import check, to_dict

SCENE_SOURCES = ("procedural", "robothor-2021")


RECORD_WRITERS = ("auto", *WRITERS)


@dataclass(frozen=True)
class RecordConfig:
    """One recording: which episodes, which policy, how files are written, and the env (its own
    config, with the reward scheme). `env.seed` and `env.order` are the recording's: its `seed`,
    and episodes picked by plan."""

    out: str = ""  # recording directory (created)
    episodes: int = 20
    policy: str = "expert"  # expert | random
    workers: int = 1  # processes (or Ray actors), each writing its own episode files
    backend: str = "local"  # local (processes on this machine) | ray (actors across a Ray cluster)
    ray_address: str = ""  # the Ray cluster to join (`ray start --head` prints it); empty: start one here
    seed: int = 0
    scenes: str = "procedural"  # procedural (generated on the fly, or env.dataset_dir) | robothor-2021
    image_codec: str = "raw"  # raw | png | jpeg
    compression: str = "zstd"  # MCAP chunk compression: zstd (the default, by measurement: data/README.md) | lz4 | none
    flush_every: int = 4  # steps per chunk: the most a kill can lose of the episode in flight
    writer: str = "auto"  # auto | thread | process | inline: where the files are written (`writer_choice`)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(split="val", order="sequential"))

    ALIASES: ClassVar[dict[str, str]] = {"reward": "env.reward"}

    def __post_init__(self) -> None:
        check(self.episodes >= 1, "episodes", f"must be at least 1, got {self.episodes!r}")
        check(1 <= self.workers <= 256, "workers", f"must be from 1 to 256, got {self.workers!r}")
        check(0 <= self.seed < 2**31, "seed", f"must be from 0 to 2**31 - 1, got {self.seed!r}")
        check(self.policy in POLICIES, "policy", f"must be one of {', '.join(POLICIES)}, got {self.policy!r}")
        check(self.scenes in SCENE_SOURCES, "scenes", f"must be one of {', '.join(SCENE_SOURCES)}, got {self.scenes!r}")
        check(self.image_codec in IMAGE_CODECS, "image_codec",
              f"must be one of {', '.join(IMAGE_CODECS)}, got {self.image_codec!r}")
        check(self.compression in COMPRESSIONS, "compression",
              f"must be one of {', '.join(COMPRESSIONS)}, got {self.compression!r}")
        check(self.flush_every >= 1, "flush_every", f"must be at least 1, got {self.flush_every!r}")
        check(self.writer in RECORD_WRITERS, "writer",
              f"must be one of {', '.join(RECORD_WRITERS)}, got {self.writer!r}")
        check(self.backend in BACKENDS, "backend", f"must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        check(self.env.seed in (0, self.seed), "env.seed", f"is the recording's seed ({self.seed}); set seed instead")
        object.__setattr__(self, "env", replace(self.env, seed=self.seed, order="sequential"))

    def env_config(self) -> EnvConfig:
        """The env, with the challenge's episodes found for `scenes: robothor-2021`."""
        if self.scenes == "robothor-2021" and self.env.dataset_dir is None:
            found = default_dataset_dir()
            if found is None:
                raise ObjnavError("--scenes robothor-2021 needs the episodes: objnav-data fetch robothor-2021 "
                                  "--dest DIR, then --dataset DIR")
            return replace(self.env, dataset_dir=str(found))
        return self.env

    def writer_choice(self) -> str:
        """`writer`, with `auto` the writer process for a recording in one local process where its
        messages go through the shared log (x86-64: `step_log.ORDERED`), else the writer thread (the
        workers have the cores; elsewhere every message takes the pipe). Measured (data/README.md,
        2026-12-24, 3 runs each, wall time): 20 expert episodes at 224x224 1.99-2.17 s against the
        thread's 1.98-2.12, 300 random ones 2.10-2.19 against 2.11-2.25, 1,000 3.35-3.51 against
        3.43-3.83; 300 random 64x64 ones 1.93-1.95 against 1.89-2.03. The child starts while the
        env's scenes are made (`RecordingWriter.start`)."""
        if self.writer != "auto":
            return self.writer
        return "process" if self.workers == 1 and self.backend == "local" and ORDERED else "thread"

    def recorder_options(self) -> RecorderOptions:
        return RecorderOptions(self.image_codec, compression=self.compression, flush_every=self.flush_every,
                               writer=self.writer_choice())


def _plan(n_available: int, n: int, seed: int) -> list[int]:
    """Which episodes to record: a seeded sample (all of them, cycled, when n exceeds the set)."""
    rng = np.random.default_rng(seed)
    if n <= n_available:
        return sorted(rng.choice(n_available, size=n, replace=False).tolist())
    return [k % n_available for k in range(n)]


class RecordingInterrupted(KeyboardInterrupt):
    """Ctrl-C while recording on this machine: `episodes` finished ones are written and indexed."""

    def __init__(self, episodes: int) -> None:
        super().__init__(episodes)
        self.episodes = episodes


def _worker(config: RecordConfig, env_cfg: EnvConfig, jobs: list[tuple[int, int]], queue,
            rows: list | None = None, lock_fd: int | None = None, stop=None, index: bool = False) -> list[dict]:
    """Record `jobs`; their index rows, appended to `rows` as each episode ends (so an interrupted
    caller still has those of the finished episodes). `lock_fd`: the owner's writer lock, when
    the owner is this process (`RecordingWriter`'s). `stop`: an event that, once set, ends the
    work after the episode in flight (a pool worker's Ctrl-C, which its parent decides). `index`:
    the only worker, so its writer writes the recording's index at the end (a writer process's
    child, warm by then: in this process, pyarrow's first use took ~0.2 s of a 20-episode run)."""
    writer = RecordingWriter(config.out, config.recorder_options(), index_every=0, lock_fd=lock_fd)
    writer.start()  # a writer process's child starts while the env's scenes are made
    try:
        env = make_env(env_cfg)
    except BaseException:
        writer.shutdown()
        raise
    if queue is not None:
        queue.put(None)  # ready: progress rates count from here, not from scene generation
    rows = [] if rows is None else rows
    try:
        for seq, k in jobs:
            if stop is not None and stop.is_set():
                break
            row = record_episode(config, env, writer, seq, k)
            rows.append(row)
            if queue is not None:
                queue.put((row["steps"], row["success"], row["spl"]))
        if index:
            writer.close()  # every file written, every row's bytes known, then the index
        else:
            writer.drain(last=True)  # every file written, every row's bytes known
    except KeyboardInterrupt:
        writer.drain()  # the finished episodes' files written (the one in flight stays a .part, or is
        rows += writer.whole_unfinished()  # whole where its last step was handed over before its row was taken)
        raise
    finally:
        writer.shutdown()
        env.close()
    return rows


_pool_stop = None  # a pool worker's stop event, set by `_pool_start`: an Event reaches a pool's workers only that way


def _pool_start(stop) -> None:
    """A pool worker's start. A terminal's Ctrl-C reaches every process of the group; the parent,
    not the worker, decides what it means (`stop`: end after the episode in flight)."""
    global _pool_stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _pool_stop = stop


def _pool_worker(args):
    return _worker(*args, stop=_pool_stop)


def _meta(config: RecordConfig, env_cfg: EnvConfig) -> dict:
    import gymnasium
    import mcap

    from objnav_data import __version__

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                                cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"command": sys.argv, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "seed": config.seed,
            "config": to_dict(config), "writer": config.writer_choice(),  # what `auto` took
            "env_config": config_dict(env_cfg), "git_commit": commit,
            "versions": {"objnav": __version__, "python": platform.python_version(), "numpy": np.__version__,
                         "gymnasium": gymnasium.__version__, "mcap": getattr(mcap, "__version__", "?")}}


def record(config: RecordConfig, progress=None) -> dict:
    """Record and return the summary (episodes, steps, success, SPL, bytes, seconds; the start's
    seconds, to the first worker ready, and the steps per second after it)."""
    env_cfg = config.env_config()
    n_available = len(episode_set_for(env_cfg))
    plan = list(enumerate(_plan(n_available, config.episodes, config.seed)))
    refuse_existing(Path(config.out))
    owner = RecordingWriter(config.out, config.recorder_options(), meta=_meta(config, env_cfg))  # recording.json, lock
    try:
        return _record(config, env_cfg, plan, progress, owner.lock_fileno())
    finally:
        owner.release()


def refuse_existing(out: Path, flag: str = "--out") -> None:
    """One recording per directory: an existing one is never mixed with a new one."""
    if out.exists() and not out.is_dir():
        raise ObjnavError(f"{flag} {out}: exists and is not a directory; choose a new directory")
    episodes = out / "episodes"
    n = sum(1 for _ in episodes.iterdir()) if episodes.is_dir() else 0
    if n or (out / "index.parquet").exists():
        raise ObjnavError(f"{flag} {out}: already holds a recording ({n} episode files); record into a new "
                          "directory (a recording is never mixed with another)")


def _record(config: RecordConfig, env_cfg: EnvConfig, plan: list, progress, lock_fd: int | None) -> dict:
    if progress is None:
        progress = _progress_printer(len(plan))
        try:
            return _record_with(config, env_cfg, plan, progress, lock_fd)
        finally:
            progress.end_line()  # an error message starts on a line of its own
    return _record_with(config, env_cfg, plan, progress, lock_fd)


def _record_with(config: RecordConfig, env_cfg: EnvConfig, plan: list, progress, lock_fd: int | None) -> dict:
    t0 = time.perf_counter()
    nodes = None
    progress = _TimedProgress(progress)
    if config.backend == "ray":
        from objnav_data.recording.ray_record import RayRecordingInterrupted, record_on_ray

        def log(line: str) -> None:
            getattr(progress, "end_line", lambda: None)()
            print(f"objnav-record: {line}", file=sys.stderr, flush=True)
        try:
            rows, nodes = record_on_ray(config, env_cfg, plan, progress, log)
        except RayRecordingInterrupted as exc:
            _interrupted(config, exc.rows)
        write_index(Path(config.out), rows)
    elif config.workers == 1:  # its writer writes the index
        rows = []
        try:
            _worker(config, env_cfg, plan, _Callback(progress), rows, lock_fd, index=True)
        except KeyboardInterrupt:  # the finished episodes indexed, so the recording needs no repair for them
            _interrupted(config, rows)
    else:
        ctx = mp.get_context("spawn")
        manager = ctx.Manager()  # its server process ignores Ctrl-C itself
        queue, stop = manager.Queue(), ctx.Event()
        jobs = [(config, env_cfg, plan[w::config.workers], queue) for w in range(config.workers)]
        with ctx.Pool(config.workers, initializer=_pool_start, initargs=(stop,)) as pool:
            result = pool.map_async(_pool_worker, jobs)
            try:
                _follow(result, queue, progress, len(plan))
            except KeyboardInterrupt:  # each worker ends its episode in flight; their rows indexed
                stop.set()
                _interrupted(config, [r for part in result.get() for r in part])
            rows = [r for part in result.get() for r in part]
        write_index(Path(config.out), rows)
    rows.sort(key=lambda r: r["record_id"])  # in plan order, whichever worker recorded what
    seconds = time.perf_counter() - t0
    steps = sum(r["steps"] for r in rows)
    setup = min(progress.ready - t0, seconds) if progress.ready is not None else 0.0
    summary = {"episodes": len(rows), "steps": steps, "success": float(np.mean([r["success"] for r in rows])),
               "spl": float(np.mean([r["spl"] for r in rows])), "bytes": sum(r["bytes"] for r in rows),
               "seconds": seconds, "steps_per_second": steps / max(seconds, 1e-9), "setup_seconds": setup,
               "recording_steps_per_second": steps / max(seconds - setup, 1e-9)}
    if nodes is not None:  # per node: steps per second of its workers' episode time
        summary["nodes"] = {node: {**n, "steps_per_second": n["steps"] / max(n["seconds"], 1e-9)}
                            for node, n in nodes.items()}
    return summary


def _interrupted(config: RecordConfig, rows: list[dict]) -> None:
    """After Ctrl-C: the index of the finished episodes, so that the recording needs no repair for
    them; then `RecordingInterrupted`."""
    write_index(Path(config.out), sorted(rows, key=lambda r: r["record_id"]))
    raise RecordingInterrupted(len(rows)) from None


def _follow(result, queue, progress, n: int) -> None:
    """The pool's progress reports, until its `n` episodes are done (or a worker's error)."""
    done = 0
    while done < n:
        try:
            item = queue.get(timeout=0.5)
        except Exception:  # queue.Empty: just check on the pool
            if result.ready():
                result.get()  # raises a worker's error here
                return
            continue
        if item is None:
            progress(None)
            continue
        done += 1
        progress(*item)


class _TimedProgress:
    """`progress` as `_record_with` calls it, noting when the first worker was ready (its envs made,
    its writer started): the summary tells the start from the recording's own rate."""

    def __init__(self, progress) -> None:
        self._progress, self.ready = progress, None
        self.end_line = getattr(progress, "end_line", lambda: None)

    def __call__(self, steps: int | None, *rest) -> None:
        if steps is None and self.ready is None:
            self.ready = time.perf_counter()
        self._progress(steps, *rest)


class _Callback:
    def __init__(self, fn) -> None:
        self.fn = fn

    def put(self, item) -> None:
        self.fn(None) if item is None else self.fn(*item)


def _progress_printer(total: int):
    state = {"n": 0, "steps": 0, "succ": 0, "t0": None}
    line = ProgressLine()

    def update(steps: int | None, success: bool = False, spl: float = 0.0) -> None:
        if steps is None:  # a worker is ready
            state["t0"] = state["t0"] or time.perf_counter()
            return
        state["n"] += 1
        state["steps"] += steps
        state["succ"] += bool(success)
        rate = state["steps"] / max(time.perf_counter() - (state["t0"] or time.perf_counter()), 1e-9)
        line.show(f"recording: {state['n']}/{total} episodes, {state['steps']} steps, {rate:,.0f} steps/s, "
                  f"success {state['succ'] / state['n']:.2f}", last=state["n"] == total)

    update.end_line = line.end_line
    return update


def resimulate(path: str | Path) -> dict:
    """Replay a recorded episode's actions on the embedded simulator; compare poses and frames."""
    from objnav_data.recording.reader import read_episode

    ep = read_episode(path)
    meta = ep.metadata
    if meta["backend"] != "embedded":
        raise ObjnavError(f"{path}: recorded on backend {meta['backend']!r}; re-simulation is embedded-only")
    cfg = env_config(**meta["env_config"])
    if cfg.dataset_dir is None:
        cfg = replace(cfg, scenes=(meta["scene"],))
    env = make_env(cfg)
    try:
        obs, info = env.reset(options={"episode_id": meta["episode_id"], "noise_seed": int(meta["noise_seed"])})
        poses = [info["position"] + (info["rotation"], info["horizon"])]
        frames = [obs["rgb"]]
        for a in ep.actions:
            obs, _, terminated, truncated, info = env.step(int(a))
            poses.append(info["position"] + (info["rotation"], info["horizon"]))
            frames.append(obs["rgb"])
    finally:
        env.close()
    n = min(len(poses), len(ep.poses))
    got = np.array(poses[:n])
    pose_match = bool(np.array_equal(got, ep.poses[:n])) and len(poses) == len(ep.poses)
    frames = np.stack(frames[:n])
    lossless = meta["image_codec"] in ("raw", "png")
    diff = np.abs(frames.astype(np.int16) - ep.frames[:n].astype(np.int16))
    frame_match = bool((diff == 0).all()) if lossless else bool(diff.mean() < 8)
    return {"steps": len(ep.actions), "poses_match": pose_match, "frames_match": frame_match,
            "max_pose_error": float(np.abs(got - ep.poses[:n]).max()) if n else 0.0,
            "mean_frame_error": float(diff.mean()), "image_codec": meta["image_codec"]}
