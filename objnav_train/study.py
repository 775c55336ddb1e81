"""The reward-scheme study: every scheme x seed trained at an equal env-step budget on one task,
each run's best checkpoint evaluated on the task's whole val set, and the comparison as tables
(mean and 95% confidence interval over seeds), learning curves and trajectory figures.

`objnav-train study CONFIG --out DIR [--seeds 3] [--schemes a,b,...]`. Resumable run by run: a run
with `done.json` is skipped, a cut one continues from its last checkpoint (the exact resume of
`objnav-train --resume`), and evaluations are cached per checkpoint. Outputs under DIR:
`runs/SCHEME/seedK/` (each run), `agents/SCHEME.pt` (the best seed's agent, slim: the study's results
stay reportable with every `checkpoints/` folder deleted), `table.csv|parquet` (per scheme), `by_difficulty.csv`,
`by_distance.csv`, `learning_curves.png`, `success_vs_distance.png`, `trajectories.png` and
`trajectories.rrd` (each scheme's best agent on the same val episodes), `study.json`.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from objnav_data.dataset.task import DIFFICULTIES
from objnav_data.env import episode_set_for, make_env
from objnav_data.env.policies import RandomPolicy
from objnav_data.env.rewards import SCHEMES, reward_config
from objnav_data.errors import ObjnavError

from .config import TrainConfig
from .intervals import mean_ci, unit_mean_ci

STUDY_SCHEMES = ("sparse", "baseline", "explore-till-seen-delta", "explore-till-seen-count", "rnd", "rnd-till-seen",
                 "ngu-till-seen")  # the study's seven (spec section 7)


@dataclass(frozen=True)
class StudySettings:
    """What the study adds to the task's TrainConfig."""

    out: str
    schemes: tuple[str, ...] = STUDY_SCHEMES
    seeds: int = 3
    train_episodes: int = 200  # train-split episodes evaluated for the generalisation gap
    trajectories: int = 4  # val episodes shown for each scheme's best agent
    random_repeats: int = 5  # passes of the uniform random policy over the val set (its baseline)
    parallel: int = 1  # runs trained at once, each in its own process (one per core pays on a CPU machine)

    def __post_init__(self) -> None:
        bad = [s for s in self.schemes if s not in SCHEMES]
        if bad:
            raise ObjnavError(f"--schemes: unknown {', '.join(bad)}; known: {', '.join(SCHEMES)}")
        if not self.schemes:
            raise ObjnavError("--schemes: give at least one scheme")
        if not 1 <= self.seeds <= 100:
            raise ObjnavError(f"--seeds must be from 1 to 100, got {self.seeds}")
        if not 1 <= self.parallel <= 64:
            raise ObjnavError(f"--parallel must be from 1 to 64, got {self.parallel}")


def run_config(base: TrainConfig, settings: StudySettings, scheme: str, seed: int) -> TrainConfig:
    out = Path(settings.out) / "runs" / scheme / f"seed{seed}"
    return replace(base, out=str(out), seed=base.seed + seed, env=replace(base.env, reward=reward_config(scheme)))


def train_one(cfg: TrainConfig, label: str, log=print, until_update: int | None = None) -> bool:
    """One run of the study, trained or resumed; True when it is done (`done.json` written)."""
    from .run import train

    run = Path(cfg.out)
    resume = (run / "checkpoints" / "latest.pt").exists()
    log(f"{label}: {'resuming' if resume else 'training'} -> {run}")
    result = train(cfg, resume=resume, log=lambda line: log(f"  [{label}] {line}"), until_update=until_update)
    if result["updates"] >= cfg.n_updates:
        (run / "done.json").write_text(json.dumps({"updates": result["updates"], "env_steps": result["env_steps"]}))
        return True
    return False


def _train_in_process(args) -> bool:
    cfg, label = args
    return train_one(cfg, label, log=lambda line: print(line, flush=True))


def run_all(base: TrainConfig, settings: StudySettings, log=print, until_update: int | None = None) -> bool:
    """Train every run not done yet (`settings.parallel` at once, each in its own process); True when
    all are done. With `until_update` (serial only), the first run that is not done stops at that update
    and the study stops there (an interruption, for tests)."""
    # seed-major: a study cut short still has every scheme at its first seeds
    runs = [(s, k) for k in range(settings.seeds) for s in settings.schemes]
    todo = []
    for n, (scheme, seed) in enumerate(runs, 1):
        cfg = run_config(base, settings, scheme, seed)
        label = f"[{n}/{len(runs)}] {scheme} seed {seed}"
        if (Path(cfg.out) / "done.json").exists():
            log(f"{label}: done")
        else:
            todo.append((cfg, label))
    if settings.parallel == 1 or until_update is not None:
        for cfg, label in todo:
            if not train_one(cfg, label, log, until_update) and until_update is not None:
                return False
        return True
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(settings.parallel, maxtasksperchild=1) as pool:
        done = pool.map(_train_in_process, todo, chunksize=1)
    return all(done)


def _checkpoint(run: Path) -> Path:
    best = run / "checkpoints" / "best.pt"
    return best if best.exists() else run / "checkpoints" / "latest.pt"


def _digest(path: Path) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()[:16]


def agent_file(run: Path) -> Path:
    """The run's best agent: its checkpoint, or once the checkpoints are gone (a study's committed
    results keep no checkpoints), the slim copy `agents/SCHEME.pt` written for the scheme's best seed."""
    ckpt = _checkpoint(run)
    if ckpt.exists():
        return ckpt
    slim = run.parents[2] / "agents" / f"{run.parent.name}.pt"
    if slim.exists() and _slim_source(slim) == f"{run.parent.name}/{run.name}":
        return slim
    raise ObjnavError(f"{run}: no checkpoint (checkpoints/ is gone) and agents/{slim.name} is another seed's; "
                      "re-train this run (delete its done.json) to draw or re-evaluate it")


def _slim_source(path: Path) -> str:
    import torch

    return torch.load(path, map_location="cpu", weights_only=False).get("study_source", "")


def write_slim_agent(run: Path, out: Path) -> Path:
    """`out/agents/SCHEME.pt`: the run's best agent alone (weights, model, config, counters; no
    optimizer or sampler state), small enough to commit and loadable by `objnav-train eval`."""
    from .checkpoint import load, save

    path = out / "agents" / f"{run.parent.name}.pt"
    ckpt = _checkpoint(run)
    if not ckpt.exists():  # checkpoints gone: the slim copy must already be this run's
        agent_file(run)
        return path
    state = load(ckpt, "study")
    keep = {k: state[k] for k in ("config", "model", "agent", "update", "env_steps", "best_val") if k in state}
    save(path, {**keep, "study_source": f"{run.parent.name}/{run.name}"})
    return path


def evaluate_run(run: Path, split: str, episodes: int | None) -> list[dict]:
    """The run's best checkpoint on `split`, cached beside the run and keyed by the checkpoint's bytes;
    a run whose checkpoints are gone (committed results) answers from its cache."""
    from .checkpoint import load_agent
    from .evaluate import evaluate_agent

    cache = run / f"study_eval_{split}.parquet"
    ckpt = _checkpoint(run)
    cached = pq.read_table(cache) if cache.exists() else None
    stored = (cached.schema.metadata or {}).get(b"key", b"").decode() if cached is not None else ""
    if not ckpt.exists():
        if cached is not None and stored.endswith(f":{episodes}"):
            return cached.to_pylist()
        raise ObjnavError(f"{run}: no checkpoint and no cached {split} evaluation of {episodes or 'all'} episodes; "
                          "re-train this run (delete its done.json)")
    key = f"{_digest(ckpt)}:{episodes}"
    if cached is not None and stored == key:
        return cached.to_pylist()
    agent, cfg, _ = load_agent(ckpt)
    rows = evaluate_agent(agent, cfg.val_env(split), episodes=episodes, seed=cfg.seed + 777)["rows"]
    table = pa.Table.from_pylist(rows).replace_schema_metadata({"key": key})
    pq.write_table(table, cache)
    return rows


def random_baseline(base: TrainConfig, repeats: int) -> list[dict]:
    """The uniform random policy over the whole val set of `base` (a run's seed draws the task's
    procedural episodes, so each seed has its own), `repeats` passes with other seeds."""
    env = make_env(base.val_env("val"))
    rows = []
    try:
        for r in range(repeats):
            policy = RandomPolicy(1000 + r)
            for index in range(len(env.episodes)):
                _, info = env.reset(options={"episode_index": index, "noise_seed": 7919 * r + index})
                done = False
                while not done:
                    _, _, term, trunc, info = env.step(policy(env))
                    done = term or trunc
                rows.append({"success": bool(info["success"]), "spl": float(info["spl"]),
                             "difficulty": info["difficulty"]})
    finally:
        env.close()
    return rows


def _mean(rows: list[dict], key: str, where=None) -> float:
    sel = [r[key] for r in rows if where is None or where(r)]
    return float(np.mean(sel)) if sel else math.nan


def tables(per_run: dict, random_by_seed: dict[int, list[dict]]) -> dict[str, pa.Table]:
    """`per_run[(scheme, seed)] = {"val": rows, "train": rows}` and the random policy's rows on each
    seed's val set -> the study's tables. Each run is compared with the random policy on its own
    seed's val set (`val_success_x_random_per_seed`, its minimum `val_success_x_random_min`)."""
    random_success = {k: _mean(rows, "success") for k, rows in random_by_seed.items()}
    schemes = list(dict.fromkeys(s for s, _ in per_run))
    main, diff = [], []
    for s in schemes:
        runs = [v for (sc, _), v in per_run.items() if sc == s]
        row = {"scheme": s, "seeds": len(runs)}
        for metric in ("success", "spl"):
            val = [_mean(r["val"], metric) for r in runs]
            train = [_mean(r["train"], metric) for r in runs]
            for name, values in ((f"val_{metric}", val), (f"train_{metric}", train),
                                 (f"gap_{metric}", [a - b for a, b in zip(train, val)])):
                m, lo, hi = (mean_ci if name.startswith("gap") else unit_mean_ci)(values)
                row.update({name: m, f"{name}_ci_low": lo, f"{name}_ci_high": hi})
            row[f"val_{metric}_per_seed"] = json.dumps([round(v, 4) for v in val])
        ratios = [_mean(v["val"], "success") / random_success[k] if random_success.get(k) else math.nan
                  for (sc, k), v in per_run.items() if sc == s]
        row["val_success_x_random_per_seed"] = json.dumps([round(x, 2) for x in ratios])
        row["val_success_x_random_min"] = float(min(ratios)) if ratios else math.nan
        row["val_episodes"] = len(runs[0]["val"])
        main.append(row)
        for d in DIFFICULTIES:
            r = {"scheme": s, "difficulty": d}
            for metric in ("success", "spl"):
                m, lo, hi = unit_mean_ci([_mean(x["val"], metric, lambda e: e["difficulty"] == d) for x in runs])
                r.update({f"val_{metric}": m, f"val_{metric}_ci_low": lo, f"val_{metric}_ci_high": hi})
            r["episodes"] = sum(1 for e in runs[0]["val"] if e["difficulty"] == d)
            diff.append(r)
    rnd = {"scheme": "random (uniform)", "seeds": len(random_by_seed),
           "val_episodes": len(next(iter(random_by_seed.values()), []))}
    for metric in ("success", "spl"):
        values = [_mean(rows, metric) for rows in random_by_seed.values()]
        m, lo, hi = unit_mean_ci(values)
        rnd.update({f"val_{metric}": m, f"val_{metric}_ci_low": lo, f"val_{metric}_ci_high": hi,
                    f"val_{metric}_per_seed": json.dumps([round(v, 4) for v in values])})
    main.append({k: rnd.get(k) for k in main[0]} if main else rnd)
    # success against start distance: bins over the val starts, pooled over seeds
    starts = np.array([e["start_geodesic"] for v in per_run.values() for e in v["val"]], dtype=float)
    finite = starts[np.isfinite(starts)]
    edges = np.linspace(0.0, float(finite.max()) + 1e-9, 7) if len(finite) else np.array([0.0, 1.0])
    dist = []
    for s in schemes:
        rows = [e for (sc, _), v in per_run.items() if sc == s for e in v["val"]]
        g = np.array([e["start_geodesic"] for e in rows], dtype=float)
        for a, b in zip(edges[:-1], edges[1:]):
            sel = [e for e, x in zip(rows, g) if a <= x < b]
            dist.append({"scheme": s, "distance_low": float(a), "distance_high": float(b), "episodes": len(sel),
                         "success": _mean(sel, "success"), "spl": _mean(sel, "spl")})
    return {"table": pa.Table.from_pylist(main), "by_difficulty": pa.Table.from_pylist(diff),
            "by_distance": pa.Table.from_pylist(dist)}


def learning_curves(settings: StudySettings, out: Path, window: int = 64) -> Path:
    """Training success and SPL of every scheme: per seed a rolling mean, the band over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import rolling

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, scheme in enumerate(settings.schemes):
        for ax, key in zip(axes, ("success", "spl")):
            curves = []
            for seed in range(settings.seeds):
                metrics = Path(settings.out) / "runs" / scheme / f"seed{seed}" / "metrics.parquet"
                if not metrics.exists():
                    continue
                m = pq.read_table(metrics).to_pydict()
                if key not in m:
                    continue
                x = np.array(m["env_steps"], dtype=float)
                y, _ = rolling(np.array(m[key], dtype=float), window)
                curves.append((x, y))
                ax.plot(x, y, color=colours[c % len(colours)], alpha=0.25, lw=0.8)
            if not curves:
                continue
            n = max(len(x) for x, _ in curves)  # seeds still running are shorter: the mean of those present
            x = max(curves, key=lambda xy: len(xy[0]))[0]
            ys = np.full((len(curves), n), np.nan)
            for k, (_, y) in enumerate(curves):
                ys[k, :len(y)] = y
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: no seed there
                mean, low, high = np.nanmean(ys, 0), np.nanmin(ys, 0), np.nanmax(ys, 0)
            ax.plot(x, mean, color=colours[c % len(colours)], lw=2, label=f"{scheme} ({len(curves)} seeds)")
            ax.fill_between(x, low, high, color=colours[c % len(colours)], alpha=0.15)
    for ax, key in zip(axes, ("training success", "training SPL")):
        ax.set_title(f"{key} ({window}-update rolling mean per seed; band: range over seeds)")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    path = out / "learning_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def distance_figure(dist: pa.Table, random_success: float, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    rows = dist.to_pylist()
    for scheme in dict.fromkeys(r["scheme"] for r in rows):
        sel = [r for r in rows if r["scheme"] == scheme and r["episodes"]]
        ax.plot([(r["distance_low"] + r["distance_high"]) / 2 for r in sel], [r["success"] for r in sel], "o-",
                label=scheme)
    ax.axhline(random_success, color="grey", ls="--", label=f"uniform random ({random_success:.3f})")
    ax.set_xlabel("start's geodesic distance to the nearest goal cell (m)")
    ax.set_ylabel("val success (pooled over seeds)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = out / "success_vs_distance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectories(base: TrainConfig, settings: StudySettings, best: dict[str, Path], out: Path) -> list[Path]:
    """Each scheme's best agent on the same val episodes (the first seed's: a seed draws the
    procedural episodes too): recorded, drawn side by side, one .rrd."""
    import shutil
    import subprocess
    import sys

    from objnav_data.recording.reader import Recording

    from .checkpoint import load_agent
    from .evaluate import evaluate_agent, spread_indices

    picks = spread_indices(len(episode_set_for(base.val_env("val"))), settings.trajectories)
    folder = out / "trajectories"
    shutil.rmtree(folder, ignore_errors=True)
    files = []
    for scheme, run in best.items():  # every agent on the first seed's val episodes, whichever seed it is
        agent, cfg, _ = load_agent(agent_file(run))
        rec = folder / scheme
        evaluate_agent(agent, replace(cfg.val_env("val"), seed=base.env.seed), indices=picks, seed=base.seed + 777,
                       record=str(rec), policy_name=scheme)
        files += [str(rec / row["file"]) for row in Recording(rec).index.to_pylist()]
    png, rrd = out / "trajectories.png", out / "trajectories.rrd"
    # drawn by objnav-view itself (the viewer sits above the trainer: called, not imported)
    done = subprocess.run([sys.executable, "-m", "viewers.cli", *files, "--png", str(png), "--save", str(rrd)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise ObjnavError(f"objnav-view could not draw the trajectories: {done.stderr.strip()[-300:]}")
    return [png, rrd]


def run_study(base: TrainConfig, settings: StudySettings, log=print, until_update: int | None = None,
              report: bool = False) -> dict:
    """Train what is left, evaluate, and write the outputs; returns the main table's rows. `report`
    trains nothing: the outputs of the runs finished so far (a look at a study in progress)."""
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps({"schemes": list(settings.schemes), "seeds": settings.seeds,
                                                "steps_per_run": base.steps, "task_env": _env_summary(base)},
                                               indent=2))
    if not report and not run_all(base, settings, log, until_update):
        log("study interrupted (--until-update); run the same command again to continue")
        return {}
    per_run, best = {}, {}
    for scheme in settings.schemes:
        seeds = []
        for seed in range(settings.seeds):
            run = Path(run_config(base, settings, scheme, seed).out)
            if not (run / "done.json").exists():  # only with report: runs still to train are left out
                continue
            log(f"evaluating {scheme} seed {seed} on the whole val set...")
            per_run[(scheme, seed)] = {"val": evaluate_run(run, "val", None),
                                       "train": evaluate_run(run, "train", settings.train_episodes)}
            seeds.append((seed, _mean(per_run[(scheme, seed)]["val"], "success")))
        if seeds:
            best[scheme] = Path(run_config(base, settings, scheme, max(seeds, key=lambda s: s[1])[0]).out)
            log(f"best {scheme} agent: {write_slim_agent(best[scheme], out)}")
    if not per_run:
        raise ObjnavError(f"{out}: no finished run to report yet; run the study without --report")
    seeds = sorted({k for _, k in per_run})
    random_by_seed = {k: random_baseline(run_config(base, settings, settings.schemes[0], k), settings.random_repeats)
                      for k in seeds}
    t = tables(per_run, random_by_seed)
    written = []
    for name, table in t.items():
        pacsv.write_csv(table, out / f"{name}.csv")
        written.append(out / f"{name}.csv")
    pq.write_table(t["table"], out / "table.parquet")
    written.append(learning_curves(settings, out))
    written.append(distance_figure(t["by_distance"], t["table"].to_pylist()[-1]["val_success"], out))
    written += trajectories(base, settings, best, out)
    for path in written:
        log(f"wrote {path}")
    return {"rows": t["table"].to_pylist(), "written": written}


def _env_summary(cfg: TrainConfig) -> dict:
    e = cfg.env
    return {"frame": [e.width, e.height], "n_actions": e.n_actions, "difficulties": list(e.difficulties),
            "procedural_scenes": e.procedural_scenes, "episodes_per_scene": e.episodes_per_scene,
            "max_steps": e.max_steps, "model": cfg.model.name}


def _known(value) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def _cell(row: dict, key: str) -> str:
    """`mean [low, high]`, the mean alone without an interval, `-` without a value."""
    m, lo, hi = row.get(key), row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
    if not _known(m):
        return "-"
    return f"{m:.3f}" + (f" [{lo:.3f}, {hi:.3f}]" if _known(lo) else "")


def format_table(rows: list[dict]) -> str:
    lines = [f"{'scheme':<26} {'seeds':>5}  {'val success (95% CI)':>26}  {'val SPL (95% CI)':>26}  {'gap':>7}"
             f"  {'x random (min)':>14}"]
    for r in rows:
        gap = f"{r['gap_success']:+.3f}" if _known(r.get("gap_success")) else "-"
        times = f"{r['val_success_x_random_min']:.2f}" if _known(r.get("val_success_x_random_min")) else "-"
        lines.append(f"{r['scheme']:<26} {r['seeds']:>5}  {_cell(r, 'val_success'):>26}  {_cell(r, 'val_spl'):>26}  "
                     f"{gap:>7}  {times:>14}")
    return "\n".join(lines)
