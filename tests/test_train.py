"""The live PPO trainer: a short run, exact resume after SIGKILL, recording, eval and plot."""

import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from killing import kill_when
from objnav_data.cli.main import main as data_main
from objnav_train.cli import main as train_main

SMALL = ["--workers", "2", "--rollout", "16", "--size", "32", "--checkpoint-every", "1", "--val-episodes", "4",
         "--num-minibatches", "2", "--seed", "7"]


def _config(tmp_path: Path) -> Path:
    cfg = tmp_path / "small.yaml"
    cfg.write_text("env:\n  procedural_scenes: 1\n  episodes_per_scene: 12\n  max_steps: 40\n"
                   "  reward: explore-till-seen-count\n")
    return cfg


def _params(run: Path) -> dict:
    return torch.load(run / "checkpoints" / "latest.pt", map_location="cpu", weights_only=False)["agent"]


def test_short_run_writes_a_run_directory(tmp_path, capsys):
    run = tmp_path / "run"
    rec = tmp_path / "rec"
    code = train_main(["--config", str(_config(tmp_path)), "--out", str(run), "--steps", "96", "--record", str(rec),
                       *SMALL])
    assert code == 0
    assert (run / "config.yaml").exists() and (run / "checkpoints" / "latest.pt").exists()
    assert (run / "checkpoints" / "best.pt").exists()
    metrics = pq.read_table(run / "metrics.parquet").to_pylist()
    assert [m["update"] for m in metrics] == [1, 2, 3] and metrics[-1]["env_steps"] == 96
    assert all(np.isfinite(m["loss_total"]) for m in metrics)
    assert pq.read_table(run / "val.parquet").num_rows == 1
    out = capsys.readouterr().out
    assert "update 3/3" in out and "steps/s" in out and "SPL" in out
    # every rollout step was recorded, with the policy's outputs
    from objnav_data.recording.reader import Recording

    r = Recording(rec)
    assert r.index.num_rows >= 1
    ep = next(r.episodes(frames=False))
    assert ep.steps["has_policy"][:-1].all() and ep.action_probs.shape[1] == 6
    assert np.allclose(ep.action_probs.sum(1), 1.0, atol=1e-5) and ep.values.shape[1] == 1
    # every one of them: the episodes in flight at the end are kept as truncated ones, and the
    # recording a finished run leaves is whole (no .part files for repair)
    episodes = list(r.episodes(frames=False))
    assert sum(int((e.steps["action"] >= 0).sum()) for e in episodes) == 96
    assert sum(e.summary is None or e.summary.get("ended_by") == "truncated" for e in episodes) >= 1
    assert not list((rec / "episodes").glob(".*.part"))
    assert data_main(["verify", str(rec)]) == 0
    # evaluation tables and the distance curve, and the training curves
    assert train_main(["eval", str(run), "--split", "both", "--episodes", "4"]) == 0
    table = pq.read_table(run / "eval" / "eval_table.parquet").to_pylist()
    assert table[0]["group"] == "all" and "gap_success" in table[0] and table[0]["val_episodes"] == 4
    assert {row["value"] for row in table} >= {"Mug", "easy", "hard"}
    assert (run / "eval" / "eval_success_vs_distance.png").stat().st_size > 10_000
    assert train_main(["plot", str(run)]) == 0
    assert (run / "training_curves.png").stat().st_size > 10_000
    # a run directory is never written over, a resumed run never changed, a recording never mixed
    capsys.readouterr()
    before = (run / "checkpoints" / "latest.pt").read_bytes()
    assert train_main(["--config", str(_config(tmp_path)), "--out", str(run), "--steps", "96", *SMALL]) == 2
    assert "already holds a training run" in capsys.readouterr().err
    assert train_main(["--resume", str(run), "--reward", "sparse", "--steps", "200"]) == 2
    err = capsys.readouterr().err
    assert "env.reward.scheme ('explore-till-seen-count' in the run, 'sparse' given)" in err and "steps (96" in err
    assert train_main(["--resume", str(run), "--steps", "96"]) == 0  # the run's own settings: it continues
    assert train_main(["--resume", str(run), "--out", str(tmp_path / "elsewhere")]) == 2
    assert "a resumed run stays in its own directory" in capsys.readouterr().err
    assert train_main(["eval", str(run), "--episodes", "2", "--record", str(rec)]) == 2
    assert "--record " + str(rec) + ": already holds a recording" in capsys.readouterr().err
    assert (run / "checkpoints" / "latest.pt").read_bytes() == before


def test_resume_after_sigkill_is_exact(tmp_path):
    cfg = _config(tmp_path)
    straight = tmp_path / "straight"
    assert train_main(["--config", str(cfg), "--out", str(straight), "--steps", "160", *SMALL]) == 0  # 5 updates
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "objnav_train.cli", "--config", str(cfg), "--out", str(killed), "--steps", "160",
           *SMALL]
    def checkpointed() -> bool:
        try:
            return (pq.read_table(killed / "metrics.parquet").num_rows >= 2
                    and (killed / "checkpoints" / "latest.pt").exists())
        except Exception:  # not written yet, or mid-replace
            return False

    kill_when(cmd, checkpointed, timeout=240)
    state = torch.load(killed / "checkpoints" / "latest.pt", map_location="cpu", weights_only=False)
    assert 1 <= state["update"] < 5  # killed before the end
    assert train_main(["--resume", str(killed)]) == 0
    a, b = _params(straight), _params(killed)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k  # bit for bit
    ma = pq.read_table(straight / "metrics.parquet").to_pylist()
    mb = pq.read_table(killed / "metrics.parquet").to_pylist()
    assert [r["loss_total"] for r in ma] == [r["loss_total"] for r in mb]


def test_bad_inputs_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("stepz: 10\n")
    assert train_main(["--config", str(bad)]) == 2
    assert "stepz: unknown key; known: out, source, steps" in capsys.readouterr().err
    assert train_main(["--source", "replay", "--out", str(tmp_path / "r")]) == 2
    assert "--source replay" in capsys.readouterr().err
    assert train_main(["--resume", str(tmp_path / "nothing")]) == 2
    assert train_main(["eval", str(tmp_path / "nothing")]) == 2


def test_evaluation_subsets_spread_over_the_scenes():
    from objnav_data.env import EnvConfig
    from objnav_train.config import TrainConfig
    from objnav_train.evaluate import evaluate_agent, spread_indices
    from objnav_train.models import ModelConfig, make_agent

    assert spread_indices(100, 4) == [0, 25, 50, 75]
    assert spread_indices(3, 5) == spread_indices(3, None) == [0, 1, 2]
    cfg = TrainConfig(env=EnvConfig(procedural_scenes=2, episodes_per_scene=6, width=32, height=32, max_steps=5))
    agent = make_agent(ModelConfig(name="cnn"))
    r = evaluate_agent(agent, cfg.val_env(), episodes=2)
    assert len({row["scene"] for row in r["rows"]}) == 2  # the first two episodes share a scene


def test_critic_warmup_trains_only_the_value_head(tmp_path):
    from objnav_train.config import load_config
    from objnav_train.run import seeded_agent

    cfg = _config(tmp_path)
    warm = tmp_path / "warm"  # 2 updates, both warm-up
    assert train_main(["--config", str(cfg), "--out", str(warm), "--steps", "64", "--set", "ppo.critic_warmup=2",
                       *SMALL]) == 0
    start = seeded_agent(load_config(warm / "config.yaml")).state_dict()  # same seed: the same initial weights
    after = _params(warm)
    assert {k for k in start if not torch.equal(start[k], after[k])} == {"value.weight", "value.bias"}
    past = tmp_path / "past"  # 1 warm-up update, then PPO moves the actor too
    assert train_main(["--config", str(cfg), "--out", str(past), "--steps", "64", "--set", "ppo.critic_warmup=1",
                       *SMALL]) == 0
    changed = {k for k, v in _params(past).items() if not torch.equal(start[k], v)}
    assert {"policy.weight", "gru.weight_hh_l0", "encoder.net.0.weight"} <= changed


def test_encoder_taken_from_another_run_and_frozen(tmp_path):
    from objnav_train.config import load_config
    from objnav_train.run import seeded_agent

    cfg = _config(tmp_path)
    source = tmp_path / "source"
    assert train_main(["--config", str(cfg), "--out", str(source), "--steps", "32", *SMALL[:-1], "3"]) == 0
    frozen = tmp_path / "frozen"
    assert train_main(["--config", str(cfg), "--out", str(frozen), "--steps", "64", "--init-encoder", str(source),
                       "--freeze-encoder", *SMALL]) == 0
    start = seeded_agent(load_config(frozen / "config.yaml")).state_dict()  # fresh weights of seed 7
    src, after = _params(source), _params(frozen)
    encoder = {k for k in after if k.startswith("encoder.")}
    assert encoder and all(torch.equal(after[k], src[k]) for k in encoder)  # taken over, then unchanged
    assert not torch.equal(src["encoder.net.0.weight"], start["encoder.net.0.weight"])
    for k in ("gru.weight_hh_l0", "policy.weight", "goal.weight"):  # the rest starts fresh and learns
        assert not torch.equal(after[k], start[k]) and not torch.equal(after[k], src[k]), k
    assert train_main(["--config", str(cfg), "--out", str(tmp_path / "x"), "--steps", "32",
                       "--init-encoder", str(tmp_path / "nowhere"), *SMALL]) == 2


def test_the_progress_line_keeps_only_the_episodes_it_averages(tmp_path):
    from objnav_train.metrics import RECENT, RunLog

    lines: list[str] = []
    runlog = RunLog(tmp_path, n_updates=3, log=lines.append)
    for first, end in ((0, 100), (100, 200), (200, 250)):  # three updates' episodes; successes from 200 on
        runlog.episodes.extend({"success": float(k >= 200), "spl": 0.5 * (k >= 200)} for k in range(first, end))
    assert len(runlog.episodes) == RECENT == 100  # a long run's episodes are not all held
    runlog.progress({"update": 3, "env_steps": 1000, "loss_total": 0.1}, replay=False)
    assert "success 0.50  SPL 0.25 (last 100 episodes)" in lines[-1]
