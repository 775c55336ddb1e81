"""A recording as a Minari dataset (Farama's offline-RL format), for libraries that read Minari.

Kept: per complete episode, the observations the policy saw (`rgb` frames, `goal` index, `depth`
when recorded) at t = 0..T, the T actions, rewards, terminations (Stop) and truncations (step
limit), and in `infos` (t = 0..T, zeros at reset, as gymnasium's infos come) the reward breakdown,
the visibility flags, the action's success and the pose. Lost: episodes without their end
(truncated, or with steps lost to damage), the policy's outputs, visit-count grids, the episode
header (scene geometry, shortest path) and the per-step wall-clock times; the recording itself
keeps them. Frames are stored losslessly (no JPEG), in Minari's Arrow format.
"""

from __future__ import annotations

import os
import shutil
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from objnav_data.dataset.task import TARGET_INDEX, TARGET_TYPES
from objnav_data.env.config import MAX_DEPTH
from objnav_data.errors import ObjnavError
from objnav_data.recording.reader import RecordedEpisode, Recording
from objnav_data.recording.schema import BREAKDOWN_FIELDS

OUTCOME_FIELDS = (*BREAKDOWN_FIELDS.values(), "last_action_success")  # of the action taken from step t
STATE_FIELDS = ("target_visible", "target_seen", "x", "z", "yaw", "horizon")  # of observation t


@contextmanager
def _datasets_root(root: Path):
    """Minari finds datasets under MINARI_DATASETS_PATH; point it at `root` for the export only."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _spaces(meta: dict):
    import gymnasium as gym

    h, w = int(meta["height"]), int(meta["width"])
    spaces = {"rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8), "goal": gym.spaces.Discrete(len(TARGET_TYPES))}
    if meta.get("depth"):
        spaces["depth"] = gym.spaces.Box(0.0, MAX_DEPTH, (h, w, 1), np.float32)
    return gym.spaces.Dict(spaces), gym.spaces.Discrete(len(meta["action_names"]))


def episode_buffer(ep: RecordedEpisode, k: int):
    """One complete episode as Minari's EpisodeBuffer."""
    from minari.data_collector import EpisodeBuffer

    t = ep.n_actions_taken
    obs = {"rgb": ep.frames[:t + 1], "goal": np.full(t + 1, TARGET_INDEX[ep.metadata["target"]], np.int64)}
    if ep.depth is not None:
        obs["depth"] = ep.depth[:t + 1, :, :, None]
    ended_by = ep.summary["ended_by"]
    terminations = [False] * t
    truncations = [False] * t
    if t:
        terminations[-1] = ended_by == "stop"
        truncations[-1] = ended_by == "max_steps"
    infos = {name: ep.steps[name][:t + 1].copy() for name in STATE_FIELDS}
    for name in OUTCOME_FIELDS:  # step row k holds what action k earned; gymnasium's info k + 1 reports it
        values = ep.steps[name]
        infos[name] = np.concatenate([np.zeros(1, values.dtype), values[:t]])
    # as lists: Minari 0.5's Arrow storage cannot read back the 1-D arrays it writes for infos
    infos = {name: values.tolist() for name, values in infos.items()}
    return EpisodeBuffer(id=k, observations=obs, actions=ep.actions.astype(np.int64), rewards=ep.rewards.tolist(),
                         terminations=terminations, truncations=truncations, infos=infos)


def export_minari(directory: str | Path, out: str | Path, dataset_id: str, progress=None) -> dict:
    """Write the recording's complete episodes as the Minari dataset `dataset_id` under `out`."""
    try:
        import minari
    except ImportError:
        raise ObjnavError("the Minari export needs the minari package: pip install 'objnav[minari]'") from None
    rec = Recording(directory)
    out = Path(out).absolute()  # Minari joins a relative datasets root onto itself when it sizes the data
    if (out / dataset_id).exists():
        raise ObjnavError(f"{out / dataset_id}: exists; choose another --dataset-id or output directory")
    rows = [r for r in rec.index.to_pylist() if r["status"] == "complete" and r["steps"] > 0]
    if not rows:
        raise ObjnavError(f"{directory}: no complete episodes to export")
    buffers, meta = [], None
    for k, row in enumerate(rows):
        ep = _read(rec, row)
        if ep is None:
            continue
        meta = meta or ep.metadata
        buffers.append(episode_buffer(ep, len(buffers)))
        if progress:
            progress(k + 1, len(rows))
    observation_space, action_space = _spaces(meta)
    policies = sorted({r["policy"] for r in rows})
    out.mkdir(parents=True, exist_ok=True)
    try:
        with _datasets_root(out), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # Minari's advice to set a permalink, email and env spec
            minari.create_dataset_from_buffers(
                dataset_id, buffers, observation_space=observation_space, action_space=action_space,
                algorithm_name=",".join(policies), author="objnav", data_format="arrow", jpeg_encoding=False,
                description=f"objnav recording {rec.directory} ({meta['backend']} backend, reward "
                            f"{meta['reward_scheme']}); complete episodes only; reward breakdown in infos")
    except BaseException:  # a full disk, a kill: no half-written dataset left under the id
        shutil.rmtree(out / dataset_id, ignore_errors=True)
        raise
    return {"episodes": len(buffers), "skipped": len(rec.index) - len(buffers), "path": out / dataset_id,
            "problems": rec.problems}


def _read(rec: Recording, row: dict) -> RecordedEpisode | None:
    from objnav_data.recording.reader import RecordingError, read_episode

    try:
        ep = read_episode(rec.directory / row["file"])
    except RecordingError as exc:
        rec.problems.append(str(exc))
        return None
    return None if ep.gaps or ep.truncated else ep
