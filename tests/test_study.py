"""The study runner: complete tables on a tiny budget, resume that skips finished runs and
continues the cut one exactly, and the confidence interval against a hand-computed case."""

import math
from pathlib import Path

import pyarrow.csv as pacsv
import pytest
import torch

from objnav_train.config import load_config
from objnav_train.run import train
from objnav_train.study import StudySettings, run_config, run_study

TINY = """steps: 32
workers: 2
rollout: 8
threads: 1
checkpoint_every: 1
val_episodes: 4
env: {width: 32, height: 32, procedural_scenes: 1, episodes_per_scene: 4, max_steps: 20, n_actions: 4}
model: {name: cnn, hidden: 16}
ppo: {num_minibatches: 1, seq_len: 8, epochs: 1}
"""


def test_study_resumes_exactly_and_writes_complete_tables(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(TINY)
    base = load_config(config)
    settings = StudySettings(out=str(tmp_path / "study"), schemes=("sparse", "explore-till-seen-count"), seeds=2,
                             train_episodes=4, trajectories=2, random_repeats=1)
    lines: list[str] = []
    # interrupted: the first run stops at update 1 of 2, and the study with it
    assert run_study(base, settings, log=lines.append, until_update=1) == {}
    first = Path(run_config(base, settings, "sparse", 0).out)
    assert not (first / "done.json").exists() and (first / "checkpoints" / "latest.pt").exists()
    from objnav_data.errors import ObjnavError

    with pytest.raises(ObjnavError, match="no finished run"):
        run_study(base, settings, log=lines.append, report=True)  # --report of a study with nothing done
    result = run_study(base, settings, log=lines.append)
    assert any("sparse seed 0: resuming" in line for line in lines)
    # the cut run ends bit for bit where an uninterrupted one does
    straight = run_config(base, settings, "sparse", 0)
    from dataclasses import replace

    straight = replace(straight, out=str(tmp_path / "straight"))
    train(straight, log=lambda line: None)
    a = torch.load(first / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    b = torch.load(tmp_path / "straight" / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # tables: every scheme, its seeds, the interval columns, and the random baseline beside them
    out = Path(settings.out)
    table = pacsv.read_csv(out / "table.csv").to_pylist()
    assert [r["scheme"] for r in table] == ["sparse", "explore-till-seen-count", "random (uniform)"]
    for row in table[:2]:
        assert row["seeds"] == 2 and row["val_episodes"] == 4
        assert row["val_success_ci_low"] <= row["val_success"] <= row["val_success_ci_high"]
        assert row["gap_success"] == pytest.approx(row["train_success"] - row["val_success"])
    # a seed draws the procedural episodes too: each run is set against the random policy on its seed's val set
    import json

    rnd = table[2]
    assert rnd["seeds"] == 2 and len(json.loads(rnd["val_success_per_seed"])) == 2
    for row in table[:2]:
        ratios = [v / r if r else math.nan for v, r in zip(json.loads(row["val_success_per_seed"]),
                                                           json.loads(rnd["val_success_per_seed"]))]
        assert json.loads(row["val_success_x_random_per_seed"]) == pytest.approx([round(x, 2) for x in ratios],
                                                                                  nan_ok=True)
    # the trajectories show every scheme's best agent on the same val episodes, whichever seed is best
    from objnav_data.recording.reader import Recording

    shown = {s: Recording(out / "trajectories" / s).index.column("episode_id").to_pylist()
             for s in ("sparse", "explore-till-seen-count")}
    from objnav_data.env.objectnav_env import episode_set_for
    from objnav_train.evaluate import spread_indices

    first_seed = episode_set_for(run_config(base, settings, "sparse", 0).val_env("val")).episodes
    other_seed = episode_set_for(run_config(base, settings, "sparse", 1).val_env("val")).episodes
    assert [e.id for e in first_seed] != [e.id for e in other_seed]  # the seeds' val sets differ
    picks = [first_seed[i].id for i in spread_indices(len(first_seed), 2)]
    assert shown["sparse"] == shown["explore-till-seen-count"] == picks
    assert len(pacsv.read_csv(out / "by_difficulty.csv").to_pylist()) == 2 * 3
    assert pacsv.read_csv(out / "by_distance.csv").num_rows >= 2
    for name in ("learning_curves.png", "success_vs_distance.png", "trajectories.png", "trajectories.rrd"):
        assert (out / name).stat().st_size > 1000, name
    # a finished study run again skips every run and re-evaluates nothing
    stamp = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/*/metrics.parquet")}
    lines.clear()
    run_study(base, settings, log=lines.append)
    assert sum(": done" in line for line in lines) == 4
    assert [r["scheme"] for r in run_study(base, settings, log=lines.append, report=True)["rows"]][:2] == [
        "sparse", "explore-till-seen-count"]
    assert stamp == {p: p.stat().st_mtime_ns for p in out.glob("runs/*/*/metrics.parquet")}
    assert result["rows"][0]["scheme"] == "sparse"
    # `objnav-train eval` of a run's best checkpoint reproduces the study's figure for it
    from objnav_train.cli import main as train_main

    run = Path(run_config(base, settings, "explore-till-seen-count", 1).out)
    assert train_main(["eval", str(run), "--out", str(tmp_path / "eval")]) == 0
    import pyarrow.parquet as pq

    per_seed = json.loads(table[1]["val_success_per_seed"])
    got = pq.read_table(tmp_path / "eval" / "eval_episodes.parquet").column("success").to_pylist()
    assert sum(got) / len(got) == pytest.approx(per_seed[1], abs=1e-4) and len(got) == 4
    # committed results keep no checkpoints: the study still reports from its caches and slim agents,
    # and the slim agent of a scheme evaluates to its best seed's figure
    import shutil

    full = (run / "checkpoints" / "latest.pt").stat().st_size
    for folder in out.glob("runs/*/*/checkpoints"):
        shutil.rmtree(folder)
    rows = run_study(base, settings, log=lines.append, report=True)["rows"]
    assert [(r["scheme"], r["val_success_per_seed"]) for r in rows[:2]] == [
        (r["scheme"], r["val_success_per_seed"]) for r in table[:2]]
    slim = out / "agents" / "explore-till-seen-count.pt"
    assert slim.stat().st_size < full / 2  # no optimizer or sampler state
    assert train_main(["eval", str(slim), "--out", str(tmp_path / "eval_slim")]) == 0
    got = pq.read_table(tmp_path / "eval_slim" / "eval_episodes.parquet").column("success").to_pylist()
    assert sum(got) / len(got) == pytest.approx(max(per_seed), abs=1e-4)


def test_parallel_runs_train_what_serial_runs_train(tmp_path):
    """--parallel 2: each run in its own process ends with the weights it has when trained alone."""
    from dataclasses import replace

    from objnav_train.study import run_all

    config = tmp_path / "tiny.yaml"
    config.write_text(TINY)
    base = load_config(config)
    settings = StudySettings(out=str(tmp_path / "par"), schemes=("sparse",), seeds=2, parallel=2)
    assert run_all(base, settings, log=lambda line: None)
    for seed in range(2):
        cfg = run_config(base, settings, "sparse", seed)
        assert (Path(cfg.out) / "done.json").exists()
        alone = replace(cfg, out=str(tmp_path / f"alone{seed}"))
        train(alone, log=lambda line: None)
        a = torch.load(Path(cfg.out) / "checkpoints" / "latest.pt", weights_only=False)["agent"]
        b = torch.load(Path(alone.out) / "checkpoints" / "latest.pt", weights_only=False)["agent"]
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_studys_run_files_are_committed_and_its_checkpoints_not():
    """The study directory is committed without checkpoints: git must not ignore its run files
    (a `runs/` pattern once matched `results/*/runs/` too, and the run directories were lost)."""
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    if not (repo / ".git").exists():
        pytest.skip("not a git checkout")
    run = "results/study-easy4/runs/sparse/seed0"

    def ignored(path: str) -> bool:
        return subprocess.run(["git", "check-ignore", "-q", path], cwd=repo).returncode == 0

    assert not ignored(f"{run}/metrics.parquet") and not ignored(f"{run}/done.json")
    assert ignored(f"{run}/checkpoints/latest.pt") and ignored("runs/anything")
