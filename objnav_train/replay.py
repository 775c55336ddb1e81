"""Recorded rollouts as training data: episodes as sequences, a prefetching shuffled stream, and
packing of whole episodes into (L, C) batches the recurrent learner trains on.

A sequence is one complete recorded episode, steps t = 0..T-1 (observation, the action taken from
it, what it earned, the behaviour policy's log-prob and value). Episodes are never cut, so the GRU
starts every sequence from the zero state it started the episode with when acting; several short
episodes share a column of a batch, separated by episode starts (the GRU resets there), and the
tail of a column is padding masked out of every loss.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from objnav_data.errors import ObjnavError
from objnav_data.recording.reader import Recording, RecordingError, read_episode, read_header

from .batch import Batch
from .bc import inflection_weights
from objnav_data.dataset.task import TARGET_INDEX

FEATURES_DIR = "features"


@dataclass
class Sequence:
    """One recorded episode as training data (arrays over its T acted steps)."""

    record_id: str
    obs: dict[str, np.ndarray]  # rgb (T,H,W,3) uint8 | rgb_features (T,512,7,7) float16, goal (T,), depth...
    actions: np.ndarray  # (T,) int64
    rewards: np.ndarray  # (T,) float32
    log_probs: np.ndarray | None  # (T,) behaviour policy's log pi(a_t | history), when recorded
    values: np.ndarray | None  # (T,) behaviour critic's (extrinsic) value, when recorded
    success: bool

    def __len__(self) -> int:
        return len(self.actions)


@dataclass(frozen=True)
class ReplayFiles:
    """The complete episodes of one or more recordings, and what they were recorded with."""

    files: tuple[Path, ...]
    steps: int  # acted steps in all
    env_config: dict  # the first episode's env config (frame size, scenes, reward...)
    policies: tuple[str, ...]
    skipped: int  # truncated episodes left out


BATCH_FIELDS = ("width", "height", "depth", "n_actions")  # recordings trained on together must agree on these


def replay_files(directories: list[str] | tuple[str, ...]) -> ReplayFiles:
    """Complete episodes of the given recording directories (truncated ones are left out)."""
    if not directories:
        raise ObjnavError("--source replay needs one or more recording directories: objnav-train --source replay DIR")
    files, steps, skipped, policies, first = [], 0, 0, set(), {}  # first: a complete file of each recording
    for d in directories:
        rec = Recording(d)
        index = rec.index
        for row in index.to_pylist():
            if row["status"] != "complete":
                skipped += 1
                continue
            if row["steps"] < 1:
                continue
            files.append(rec.directory / row["file"])
            first.setdefault(d, files[-1])
            steps += int(row["steps"])
            policies.add(row["policy"])
    if not files:
        raise ObjnavError(f"{', '.join(map(str, directories))}: no complete episodes to train from; "
                          "record some with objnav-record or objnav-train --record")
    configs = [(d, read_header(f, check=False)[0].get("env_config") or {}) for d, f in first.items()]
    for d, cfg in configs[1:]:  # what one batch and one agent need alike, checked before any work
        for key in BATCH_FIELDS:
            if cfg.get(key) != configs[0][1].get(key):
                raise ObjnavError(f"{d}: recorded with {key} {cfg.get(key)!r}, {configs[0][0]} with "
                                  f"{configs[0][1].get(key)!r}; train on recordings that agree on "
                                  f"{', '.join(BATCH_FIELDS)}")
    return ReplayFiles(tuple(files), steps, configs[0][1], tuple(sorted(policies)), skipped)


def features_dir(recording: Path, model: str) -> Path:
    return recording / FEATURES_DIR / model


def load_sequence(path: Path, use_features: str | None = None, depth: bool = False) -> Sequence:
    """A complete episode file as a Sequence; with `use_features` (a model name), the stored encoder
    features replace the frames (`objnav-train features`), so the frames are not decoded."""
    ep = read_episode(path, frames=use_features is None)
    if ep.truncated:
        raise RecordingError(f"{path}: a truncated episode; replay trains on complete ones (objnav-data repair)")
    if ep.gaps:
        raise RecordingError(f"{path}: steps {ep.gaps[0][0] + 1}-{ep.gaps[0][1] - 1} were lost to damage; replay "
                             "trains on whole episodes")
    t = ep.n_actions_taken
    if t < 1 or not (ep.steps["action"][:t] >= 0).all():
        raise RecordingError(f"{path}: no actions recorded")
    target = ep.metadata["target"]
    if target not in TARGET_INDEX:
        raise RecordingError(f"{path}: unknown target type {target!r}")
    obs: dict[str, np.ndarray] = {"goal": np.full(t, TARGET_INDEX[target], np.int64)}
    if use_features is None:
        obs["rgb"] = ep.frames[:t]
        if depth:
            if ep.depth is None:
                raise RecordingError(f"{path}: the model needs depth frames; record with --depth")
            obs["depth"] = ep.depth[:t]
    else:
        folder = features_dir(path.parent.parent, use_features)
        for key, suffix in (("rgb_features", ""), ("depth_features", ".depth")) if depth else (("rgb_features", ""),):
            f = folder / f"{ep.record_id}{suffix}.npy"
            if not f.exists():
                raise RecordingError(f"{f}: no stored features for this episode; run objnav-train features "
                                     f"{path.parent.parent} --model {use_features}")
            arr = np.load(f, mmap_mode="r")
            if arr.shape[0] < t:
                raise RecordingError(f"{f}: {arr.shape[0]} feature rows for {t} steps; recompute the features")
            obs[key] = np.ascontiguousarray(arr[:t])
    logp = ep.steps["log_prob"][:t].astype(np.float32) if ep.steps["has_policy"][:t].all() else None
    values = ep.values[:t, 0].astype(np.float32) if ep.values is not None and len(ep.values) >= t else None
    return Sequence(ep.record_id, obs, ep.steps["action"][:t].astype(np.int64), ep.steps["reward"][:t].astype(np.float32),
                    logp, values, bool(ep.summary and ep.summary["success"]))


class ReplayStream:
    """Sequences in a fresh seeded permutation of the episodes every pass, decoded ahead by a
    thread (torch releases the GIL while the learner computes), so reading overlaps learning.

    `position` is (pass, episodes consumed in it); a stream made with `start=position` continues
    exactly where the old one stopped (used by resume). A file that fails to load (damaged since
    it was indexed) is skipped: its one-line reason goes to `on_skip` once, and training goes on.
    """

    def __init__(self, files: tuple[Path, ...], load: Callable[[Path], Sequence], seed: int,
                 start: tuple[int, int] = (0, 0), prefetch: int = 16,
                 on_skip: Callable[[str], None] | None = None) -> None:
        self.files, self.load, self.seed = files, load, seed
        self.position = start
        self.on_skip = on_skip
        self.skipped: dict[int, str] = {}  # file number -> why
        self.wait_s = 0.0
        self._q: queue.Queue = queue.Queue(maxsize=max(prefetch, 1))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._produce, daemon=True)
        self._thread.start()

    def order(self, pass_: int) -> np.ndarray:
        return np.random.default_rng([self.seed, pass_]).permutation(len(self.files))

    def _produce(self) -> None:
        p, k = self.position
        try:
            while not self._stop.is_set():
                order = self.order(p)
                loaded, whole_pass = 0, k == 0
                while k < len(order):
                    try:
                        item = (p, k, self.load(self.files[order[k]]))
                        loaded += 1
                    except RecordingError as exc:
                        item = (p, k, (int(order[k]), str(exc)))
                    while not self._stop.is_set():
                        try:
                            self._q.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if self._stop.is_set():
                        return
                    k += 1
                if not loaded and whole_pass:  # a whole pass and not one episode read
                    raise ObjnavError("none of the recorded episodes can be read any more (each is damaged: run "
                                      "objnav-data verify on the recordings)")
                p, k = p + 1, 0
        except BaseException as exc:  # handed to the consumer, raised there
            self._q.put(exc)

    def next(self) -> Sequence:
        while True:
            t0 = time.perf_counter()
            item = self._q.get()
            self.wait_s += time.perf_counter() - t0
            if isinstance(item, BaseException):
                raise item
            p, k, seq = item
            self.position = (p, k + 1) if k + 1 < len(self.files) else (p + 1, 0)
            if not isinstance(seq, tuple):
                return seq
            number, why = seq
            if number not in self.skipped:
                self.skipped[number] = why
                if self.on_skip is not None:
                    self.on_skip(f"skipped (it no longer reads): {why}")

    def take(self, min_steps: int) -> list[Sequence]:
        """Whole sequences until at least `min_steps` steps."""
        out, n = [], 0
        while n < min_steps:
            seq = self.next()
            out.append(seq)
            n += len(seq)
        return out

    def close(self) -> None:
        self._stop.set()
        while self._thread.is_alive():
            try:
                self._q.get(timeout=0.05)
            except queue.Empty:
                pass
            self._thread.join(timeout=0.05)


def pack(seqs: list[Sequence], hidden: int, min_len: int = 64, inflection: float | None = None) -> Batch:
    """First-fit-decreasing packing of whole episodes into columns of length max(min_len, longest):
    one sequence per column, starting from the zero GRU state (the GRU is reset between episodes)."""
    length = max(min_len, max(len(s) for s in seqs))
    columns: list[list[int]] = []
    free: list[int] = []
    for i in sorted(range(len(seqs)), key=lambda i: -len(seqs[i])):
        for c, room in enumerate(free):
            if room >= len(seqs[i]):
                columns[c].append(i)
                free[c] -= len(seqs[i])
                break
        else:
            columns.append([i])
            free.append(length - len(seqs[i]))
    n_cols = len(columns)
    first = seqs[0]
    obs = {k: np.zeros((length, n_cols) + v.shape[1:], v.dtype) for k, v in first.obs.items()}
    starts = np.zeros((length, n_cols), np.float32)
    starts[0] = 1.0  # padding and column starts begin from the zero state
    mask, dones, rewards, weights = (np.zeros((length, n_cols), np.float32) for _ in range(4))
    actions = np.zeros((length, n_cols), np.int64)
    has_logp = all(s.log_probs is not None for s in seqs)
    has_values = all(s.values is not None for s in seqs)
    logp = np.zeros((length, n_cols), np.float32) if has_logp else None
    values = np.zeros((length, n_cols), np.float32) if has_values else None
    for c, members in enumerate(columns):
        t = 0
        for i in members:
            s = seqs[i]
            n = len(s)
            for k, v in s.obs.items():
                if v.shape[1:] != obs[k].shape[2:]:
                    raise ObjnavError(f"episode {s.record_id}: {k} of shape {v.shape[1:]} where the batch has "
                                      f"{obs[k].shape[2:]}; train on recordings of one frame size")
                obs[k][t:t + n, c] = v
            starts[t, c] = 1.0
            mask[t:t + n, c] = 1.0
            dones[t + n - 1, c] = 1.0  # Stop or the step limit: not bootstrapped (as live)
            actions[t:t + n, c] = s.actions
            rewards[t:t + n, c] = s.rewards
            weights[t:t + n, c] = inflection_weights(s.actions, inflection) if inflection else 1.0
            if logp is not None:
                logp[t:t + n, c] = s.log_probs
            if values is not None:
                values[t:t + n, c] = s.values
            t += n
        if t < length:
            starts[t, c] = 1.0  # padding: a fresh (masked) run
    return Batch(
        obs={k: torch.from_numpy(v) for k, v in obs.items()}, starts=torch.from_numpy(starts),
        actions=torch.from_numpy(actions), rewards=torch.from_numpy(rewards), dones=torch.from_numpy(dones),
        seq_len=length, hidden=torch.zeros(1, n_cols, hidden), mask=torch.from_numpy(mask),
        logp=torch.from_numpy(logp) if logp is not None else None,
        values=torch.from_numpy(values)[..., None] if values is not None else None,
        weights=torch.from_numpy(weights))
