"""Record rollouts of a scripted policy: the Python API behind `objnav-record`.

`record(RecordConfig(...))` runs `episodes` episodes in `workers` processes, each writing its
own episode files into one recording directory; the parent writes the index and
recording.json, and prints progress (episodes, steps/s) while they run.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .env import EnvConfig, config_dict, env_config, make_env
from .episodes import default_dataset_dir
from .errors import ObjnavError
from .policies import make_policy
from .recorder import RecorderOptions, RecordingWriter, write_index


@dataclass(frozen=True)
class RecordConfig:
    out: str
    sim: str = "embedded"
    scenes: str = "procedural"  # procedural | robothor-2021
    dataset: str | None = None  # RoboTHOR-format episodes (generated or the challenge's)
    split: str = "val"
    episodes: int = 20
    policy: str = "expert"
    reward: str = "sparse"
    workers: int = 1
    size: int = 224
    image_codec: str = "raw"
    compression: str = "none"
    flush_every: int = 4
    seed: int = 0
    num_scenes: int = 8  # procedural scenes generated on the fly when no dataset is given
    depth: bool = False
    max_steps: int = 500
    difficulties: tuple[str, ...] = ()  # only episodes of these difficulties (easy, medium, hard)

    def env_config(self) -> EnvConfig:
        dataset = self.dataset
        if self.scenes == "robothor-2021" and dataset is None:
            found = default_dataset_dir()
            if found is None:
                raise ObjnavError("--scenes robothor-2021 needs the episodes: objnav-data fetch robothor-2021 "
                                  "--dest DIR, then --dataset DIR")
            dataset = str(found)
        elif self.scenes not in ("procedural", "robothor-2021"):
            raise ObjnavError(f"--scenes must be procedural or robothor-2021, got {self.scenes!r}")
        return env_config(sim=self.sim, dataset_dir=dataset, split=self.split, procedural_scenes=self.num_scenes,
                          order="sequential", seed=self.seed, width=self.size, height=self.size, depth=self.depth,
                          reward=self.reward, max_steps=self.max_steps, difficulties=self.difficulties)


def _plan(n_available: int, n: int, seed: int) -> list[int]:
    """Which episodes to record: a seeded sample (all of them, cycled, when n exceeds the set)."""
    rng = np.random.default_rng(seed)
    if n <= n_available:
        return sorted(rng.choice(n_available, size=n, replace=False).tolist())
    return [k % n_available for k in range(n)]


def _noise_seed(seed: int, k: int) -> int:
    return int(np.random.default_rng([seed, k]).integers(2**31 - 1))


def _worker(config: RecordConfig, env_cfg: EnvConfig, jobs: list[tuple[int, int]], queue) -> list[dict]:
    env = make_env(env_cfg)
    if queue is not None:
        queue.put(None)  # ready: progress rates count from here, not from scene generation
    policy = make_policy(config.policy, seed=config.seed)
    writer = RecordingWriter(config.out, RecorderOptions(config.image_codec, compression=config.compression,
                                                         flush_every=config.flush_every), index_every=0)
    rows = []
    try:
        for seq, k in jobs:
            obs, info = env.reset(options={"episode_index": k, "noise_seed": _noise_seed(config.seed, seq)})
            if hasattr(policy, "reset"):
                policy.reset()
            episode = writer.begin(obs, info, policy=config.policy, seq=seq, seed=config.seed)
            done = False
            while not done:
                action = policy(env)
                obs, reward, terminated, truncated, info = env.step(action)
                done = episode.step(action, obs, reward, info, terminated, truncated)
            row = writer.finished(episode)
            rows.append(row)
            if queue is not None:
                queue.put((row["steps"], row["success"], row["spl"], row["bytes"]))
    finally:
        env.close()
    return rows


def _pool_worker(args):
    return _worker(*args)


def _meta(config: RecordConfig, env_cfg: EnvConfig) -> dict:
    import gymnasium
    import mcap

    from . import __version__

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                                cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"command": sys.argv, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "seed": config.seed,
            "config": asdict(config), "env_config": config_dict(env_cfg), "git_commit": commit,
            "versions": {"objnav": __version__, "python": platform.python_version(), "numpy": np.__version__,
                         "gymnasium": gymnasium.__version__, "mcap": getattr(mcap, "__version__", "?")}}


def record(config: RecordConfig, progress=None) -> dict:
    """Record and return the summary (episodes, steps, success, SPL, bytes, seconds)."""
    env_cfg = config.env_config()
    if config.workers < 1 or config.episodes < 1:
        raise ObjnavError("--workers and --episodes must be at least 1")
    from .env import episode_set_for

    n_available = len(episode_set_for(env_cfg))
    plan = list(enumerate(_plan(n_available, config.episodes, config.seed)))
    writer = RecordingWriter(config.out, RecorderOptions(config.image_codec, compression=config.compression,
                                                         flush_every=config.flush_every), meta=_meta(config, env_cfg))
    t0 = time.perf_counter()
    progress = progress or _progress_printer(len(plan))
    if config.workers == 1:
        queue = _Callback(progress)
        rows = _worker(config, env_cfg, plan, queue)
    else:
        ctx = mp.get_context("spawn")
        manager = ctx.Manager()
        queue = manager.Queue()
        jobs = [(config, env_cfg, plan[w::config.workers], queue) for w in range(config.workers)]
        with ctx.Pool(config.workers) as pool:
            result = pool.map_async(_pool_worker, jobs)
            done = 0
            while done < len(plan):
                try:
                    item = queue.get(timeout=0.5)
                except Exception:  # queue.Empty: just check on the pool
                    if result.ready():
                        result.get()  # raises a worker's error here
                        break
                    continue
                if item is None:
                    progress(None)
                    continue
                done += 1
                progress(*item)
            rows = [r for part in result.get() for r in part]
    write_index(Path(config.out), rows)
    seconds = time.perf_counter() - t0
    steps = sum(r["steps"] for r in rows)
    return {"episodes": len(rows), "steps": steps, "success": float(np.mean([r["success"] for r in rows])),
            "spl": float(np.mean([r["spl"] for r in rows])), "bytes": sum(r["bytes"] for r in rows),
            "seconds": seconds, "steps_per_second": steps / max(seconds, 1e-9)}


class _Callback:
    def __init__(self, fn) -> None:
        self.fn = fn

    def put(self, item) -> None:
        self.fn(None) if item is None else self.fn(*item)


def _progress_printer(total: int):
    state = {"n": 0, "steps": 0, "succ": 0, "t0": None, "last": 0.0}

    def update(steps: int | None, success: bool = False, spl: float = 0.0, nbytes: int = 0) -> None:
        if steps is None:  # a worker is ready
            state["t0"] = state["t0"] or time.perf_counter()
            return
        state["n"] += 1
        state["steps"] += steps
        state["succ"] += bool(success)
        now = time.perf_counter()
        if now - state["last"] > 0.5 or state["n"] == total:
            state["last"] = now
            rate = state["steps"] / max(now - state["t0"], 1e-9)
            print(f"\rrecording: {state['n']}/{total} episodes, {state['steps']} steps, {rate:,.0f} steps/s, "
                  f"success {state['succ'] / state['n']:.2f}", end="\n" if state["n"] == total else "",
                  file=sys.stderr, flush=True)

    return update


def resimulate(path: str | Path) -> dict:
    """Replay a recorded episode's actions on the embedded simulator; compare poses and frames."""
    from .recording import read_episode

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
