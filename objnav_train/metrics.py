"""A run's logs: one row per update (`metrics.parquet`), validation points (`val.parquet`), and
the progress line. Files are replaced atomically, so a kill never leaves half a table. The
metrics table is rewritten at most every `write_every_s` seconds and at every checkpoint (`flush`):
rows after the last checkpoint are dropped by `--resume` anyway, and rewriting a growing table
every update cost more than the update's bookkeeping."""

from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


RECENT = 100  # finished training episodes the progress line averages over


def progress_bar(frac: float, width: int = 30) -> str:
    return "#" * int(width * frac) + "-" * (width - int(width * frac))


def _write(rows: list[dict], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    os.replace(tmp, path)


class RunLog:
    def __init__(self, run: Path, n_updates: int, log=print, write_every_s: float = 10.0) -> None:
        self.run, self.n_updates, self.log, self.write_every_s = run, n_updates, log, write_every_s
        self._written = 0.0
        self.rows: list[dict] = []
        self.val_rows: list[dict] = []
        # the last RECENT finished training episodes (live), for the progress line; only those: a
        # 1M-step run of the CPU default ends ~430k episodes, whose infos held ~1 GB when all were kept
        self.episodes: deque[dict] = deque(maxlen=RECENT)
        self.t_start = time.perf_counter()
        self.steps_at_start = 0

    def restore(self, n_rows: int, update: int) -> None:
        """The rows up to a checkpoint (later ones were written after it, by the run that was killed)."""
        metrics, val = self.run / "metrics.parquet", self.run / "val.parquet"
        if metrics.exists():
            self.rows = pq.read_table(metrics).to_pylist()[:n_rows]
        if val.exists():
            self.val_rows = [r for r in pq.read_table(val).to_pylist() if r["update"] <= update]

    def start(self, env_steps: int) -> None:
        self.t_start, self.steps_at_start = time.perf_counter(), env_steps

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if time.perf_counter() - self._written >= self.write_every_s:
            self.flush()

    def flush(self) -> None:
        """Write every row so far (before a checkpoint, so the two agree)."""
        _write(self.rows, self.run / "metrics.parquet")
        self._written = time.perf_counter()

    def add_validation(self, row: dict) -> None:
        self.val_rows.append(row)
        _write(self.val_rows, self.run / "val.parquet")

    def progress(self, row: dict, replay: bool) -> None:
        rate = (row["env_steps"] - self.steps_at_start) / max(time.perf_counter() - self.t_start, 1e-9)
        head = f"[{progress_bar(row['update'] / self.n_updates)}] update {row['update']}/{self.n_updates}  "
        if replay:
            extra = (f"accuracy {row['accuracy']:.3f}" if "accuracy" in row else
                     f"clip {row['clip_fraction']:.3f}  kl {row['approx_kl']:.4f}")
            self.log(f"{head}{row['env_steps']} recorded steps  {rate:,.0f} samples/s  pass {row['replay_pass']}  "
                     f"loss {row['loss_total']:.3f}  {extra}  waiting for data {100 * row['replay_wait_fraction']:.0f}%")
            return
        recent = self.episodes
        succ = np.mean([e["success"] for e in recent]) if recent else float("nan")
        spl = np.mean([e["spl"] for e in recent]) if recent else float("nan")
        self.log(f"{head}{row['env_steps']} steps  {rate:,.0f} steps/s  success {succ:.2f}  SPL {spl:.2f} "
                 f"(last {len(recent)} episodes)  loss {row['loss_total']:.3f}")


def episode_means(finished: list[dict]) -> dict:
    """Success, SPL, length and return over the episodes that ended in an update (NaN for none)."""
    def mean(key: str) -> float:
        return float(np.mean([f[key] for f in finished])) if finished else float("nan")
    return {"episodes": len(finished), "success": mean("success"), "spl": mean("spl"),
            "episode_length": mean("episode_length"), "return": mean("return")}
