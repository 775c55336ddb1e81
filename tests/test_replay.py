"""Training from recordings: packing, inflection weights, the stream, BC, PPO with recorded
log-probs, stored encoder features, exact resume and bad inputs."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from torch.distributions import Categorical

from objnav_data.recording.rollouts import RecordConfig, record
from objnav_train.cli import main as train_main
from objnav_train.config import TrainConfig
from objnav_train.replay import (ReplayStream, Sequence, inflection_coefficient, inflection_weights, load_sequence,
                                 pack, replay_files)
from objnav_train.trainer import Trainer


@pytest.fixture(scope="module")
def expert_rec(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "expert"
    record(RecordConfig(out=str(out), split="train", episodes=10, size=32, num_scenes=1, max_steps=60, seed=3))
    return out


def _seq(n: int, first_action: int = 0, rid: str = "x") -> Sequence:
    return Sequence(rid, {"rgb": np.full((n, 4, 4, 3), n, np.uint8), "goal": np.zeros(n, np.int64)},
                    np.arange(first_action, first_action + n) % 6, np.arange(n, dtype=np.float32),
                    np.full(n, -1.0, np.float32), np.zeros(n, np.float32), False)


def test_pack_keeps_episodes_whole_and_masks_padding():
    seqs = [_seq(50), _seq(30), _seq(20), _seq(70), _seq(5)]
    b = pack(seqs, hidden=8, min_len=64)
    assert b.obs["rgb"].shape[:2] == (70, 3)  # 70 | 50+20 | 30+5 (first fit, longest first)
    assert b.n_steps == 175 and int(b.mask.sum()) == 175
    assert int(b.dones.sum()) == 5 and int((b.starts * b.mask).sum()) == 5
    for c in range(b.mask.shape[1]):
        col = b.obs["rgb"][:, c, 0, 0, 0].numpy()
        m = b.mask[:, c].numpy().astype(bool)
        # each episode's frames are contiguous, start with a reset and end with done
        for t in np.flatnonzero((b.starts[:, c].numpy() > 0) & m):
            n = int(col[t])
            assert (col[t:t + n] == n).all() and b.dones[t + n - 1, c] == 1 and b.rewards[t, c] == 0
    assert b.hidden.shape == (1, 3, 8) and (b.logp[b.mask > 0] == -1).all()


def test_inflection_weights_hand_computed():
    a = np.array([0, 0, 1, 1, 1, 2, 0])
    assert inflection_weights(a, 3.0).tolist() == [3, 1, 3, 1, 1, 3, 3]
    assert inflection_weights(np.array([5]), 2.0).tolist() == [2]


def test_inflection_coefficient_over_a_recording(expert_rec):
    data = replay_files([str(expert_rec)])
    coef, n, n_i = inflection_coefficient(data.files)
    actions = [load_sequence(f).actions for f in data.files]
    assert n == data.steps == sum(len(a) for a in actions)
    assert n_i == sum(1 + int(np.count_nonzero(a[1:] != a[:-1])) for a in actions)
    assert coef == pytest.approx(n / n_i) and coef > 1


def test_stream_shuffles_every_pass_and_resumes_at_its_position(expert_rec):
    data = replay_files([str(expert_rec)])
    ids = {f: load_sequence(f).record_id for f in data.files}
    s = ReplayStream(data.files, load_sequence, seed=1)
    first = [s.next().record_id for _ in range(len(data.files))]
    second = [s.next().record_id for _ in range(3)]
    pos = s.position
    rest = [s.next().record_id for _ in range(4)]
    s.close()
    assert sorted(first) == sorted(ids.values())  # a pass sees every episode once
    assert second != first[:3] and pos == (1, 3)
    s2 = ReplayStream(data.files, load_sequence, seed=1, start=pos)
    assert [s2.next().record_id for _ in range(4)] == rest
    s2.close()


def _bc_cfg(rec: Path, out: Path, **kw) -> TrainConfig:
    base = dict(out=str(out), source="replay", replay=(str(rec),), objective="bc", model="cnn", steps=1200,
                replay_batch=200, val_episodes=1, checkpoint_every=2, seed=5)
    base.update(kw)
    return TrainConfig(**base)


def test_bc_loss_decreases_on_expert_recordings(expert_rec, tmp_path):
    t = Trainer(_bc_cfg(expert_rec, tmp_path / "bc", inflection_weighting=True), log=lambda *_: None)
    assert t.cfg.width == 32 and t.cfg.procedural_scenes == 1 and t.cfg.max_steps == 60  # from the recording
    t.train()
    rows = pq.read_table(tmp_path / "bc" / "metrics.parquet").to_pylist()
    assert len(rows) == 6 and rows[-1]["env_steps"] >= 1200
    first, last = np.mean([r["loss_bc"] for r in rows[:2]]), np.mean([r["loss_bc"] for r in rows[-2:]])
    assert last < first - 0.2, (first, last)
    assert rows[-1]["accuracy"] > rows[0]["accuracy"]
    assert (tmp_path / "bc" / "checkpoints" / "latest.pt").exists()
    from objnav_train.plots import REPLAY_PANELS, plot_run

    assert plot_run(tmp_path / "bc").stat().st_size > 10_000  # learner curves and the val point
    assert all(key in rows[-1] for key, _ in REPLAY_PANELS["bc"] if key not in ("success", "spl"))


def test_replay_resume_is_exact(expert_rec, tmp_path):
    straight = _bc_cfg(expert_rec, tmp_path / "a", steps=400, replay_batch=100)
    Trainer(straight, log=lambda *_: None).train()
    half = _bc_cfg(expert_rec, tmp_path / "b", steps=400, replay_batch=100)
    t = Trainer(half, log=lambda *_: None)
    # stop after 2 of 4 updates (a checkpoint is written every 2), then resume from it
    import objnav_train.replay_train as rt

    real = rt._bc_step
    calls = {"n": 0}

    def stop_after_two(trainer, batch):
        if calls["n"] == 2:
            raise KeyboardInterrupt
        calls["n"] += 1
        return real(trainer, batch)

    rt._bc_step = stop_after_two
    try:
        with pytest.raises(KeyboardInterrupt):
            t.train()
    finally:
        rt._bc_step = real
    Trainer(half, log=lambda *_: None).train(resume=True)
    a = torch.load(tmp_path / "a" / "checkpoints" / "latest.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "checkpoints" / "latest.pt", weights_only=False)
    assert a["update"] == b["update"] == 4 and a["replay_position"] == b["replay_position"]
    for k in a["agent"]:
        assert torch.equal(a["agent"][k], b["agent"][k]), k


@pytest.fixture(scope="module")
def policy_rec(tmp_path_factory, expert_rec):
    """A checkpoint and a recording of its own episodes with log-probs and values."""
    from objnav_train.evaluate import evaluate_agent
    from objnav_train.trainer import env_config_for

    root = tmp_path_factory.mktemp("policy")
    t = Trainer(_bc_cfg(expert_rec, root / "run", steps=200), log=lambda *_: None)
    t.train()
    evaluate_agent(t.agent, env_config_for(t.cfg, split="train", order="sequential"), episodes=4, seed=1,
                   record=str(root / "rec"))
    return root / "run", root / "rec"


def test_ppo_from_replay_uses_the_recorded_log_probs(policy_rec, tmp_path):
    import objnav_train.replay_train as rt
    from objnav_train.ppo import PPOConfig

    run, rec = policy_rec
    cfg = TrainConfig(out=str(tmp_path / "ppo"), source="replay", replay=(str(rec),), objective="ppo",
                      steps=100, replay_batch=10_000, init=str(run), ppo=PPOConfig(epochs=1, num_minibatches=1))
    t = Trainer(cfg, log=lambda *_: None)
    t.init_from(str(run))
    seqs = [load_sequence(f) for f in t.replay_data.files]
    batch = pack(seqs, t.mcfg.hidden)
    assert batch.logp is not None and batch.values is not None
    with torch.no_grad():  # the learner starts as the recording policy: new log-probs == recorded ones
        logits, _, _ = t.agent(batch.obs, batch.hidden, batch.starts)
    new = Categorical(logits=logits).log_prob(batch.actions)
    assert float(((new - batch.logp).abs() * batch.mask).max()) < 1e-4
    out = rt._ppo_step(t, batch, seqs)  # one minibatch, measured before the optimizer step
    assert out["clip_fraction"] == 0.0 and abs(out["approx_kl"]) < 1e-6
    # the same update against behaviour log-probs of log(2) more: every ratio is 0.5, all clipped
    t.init_from(str(run))
    batch.logp = batch.logp + float(np.log(2.0))
    out = rt._ppo_step(t, batch, seqs)
    assert out["clip_fraction"] == pytest.approx(1.0)
    assert out["approx_kl"] == pytest.approx(0.5 - 1.0 + np.log(2.0), abs=1e-4)


def test_replay_ppo_through_the_cli(policy_rec, tmp_path, capsys):
    run, rec = policy_rec
    out = tmp_path / "cli"
    assert train_main(["--source", "replay", str(rec), "--objective", "ppo", "--init", str(run), "--steps", "60",
                       "--replay-batch", "30", "--out", str(out), "--val-episodes", "1"]) == 0
    rows = pq.read_table(out / "metrics.parquet").to_pylist()
    assert len(rows) == 2 and all(np.isfinite(r["loss_total"]) for r in rows)
    assert "recorded steps" in capsys.readouterr().out


def test_stored_features_replace_the_encoder(tmp_path):
    from objnav_data.cli.main import main as data_main
    from objnav_train.cli import load_agent

    rec = tmp_path / "rec"
    record(RecordConfig(out=str(rec), split="train", episodes=2, size=32, num_scenes=1, max_steps=12, seed=4))
    assert data_main(["features", str(rec), "--model", "rgb-resnet18", "--encoder-weights", "random"]) == 0
    folder = rec / "features" / "rgb-resnet18"
    meta = __import__("json").loads((folder / "features.json").read_text())
    assert meta["bytes_per_step"] == 512 * 7 * 7 * 2 and meta["episodes"] == 2
    out = tmp_path / "run"
    common = ["--source", "replay", str(rec), "--objective", "bc", "--model", "rgb-resnet18", "--encoder-weights",
              "random", "--steps", "10", "--replay-batch", "10", "--val-episodes", "1"]
    assert train_main(common + ["--features", "--out", str(out)]) == 0
    agent, _, _ = load_agent(out)
    ep_file = sorted((rec / "episodes").glob("*.mcap"))[0]
    frames = load_sequence(ep_file)
    feats = load_sequence(ep_file, use_features="rgb-resnet18")
    assert feats.obs["rgb_features"].dtype == np.float16 and "rgb" not in feats.obs
    with torch.no_grad():
        direct = agent.features(torch.from_numpy(frames.obs["rgb"]))
    assert torch.allclose(torch.from_numpy(np.array(feats.obs["rgb_features"])).float(), direct, rtol=1e-2, atol=1e-2)
    # other encoder weights than the features were made with: refused with a line that says what to do
    assert train_main(common + ["--features", "--seed", "9", "--out", str(tmp_path / "bad")]) == 2


def test_replay_bad_inputs_exit_2(expert_rec, tmp_path, capsys):
    assert train_main(["--source", "replay", "--out", str(tmp_path / "r")]) == 2
    assert "needs one or more recording directories" in capsys.readouterr().err
    assert train_main(["--source", "replay", str(tmp_path / "missing"), "--out", str(tmp_path / "r")]) == 2
    assert "not a recording directory" in capsys.readouterr().err
    assert train_main(["--source", "replay", str(expert_rec), "--objective", "ppo", "--steps", "10",
                       "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "no recorded log-probs" in err and "--objective bc" in err and len(err.strip().splitlines()) == 1
    assert train_main(["--source", "replay", str(expert_rec), "--features", "--out", str(tmp_path / "r")]) == 2
    assert "cnn encoder is trained" in capsys.readouterr().err
    assert train_main([str(expert_rec), "--out", str(tmp_path / "r")]) == 2
    assert "--source replay" in capsys.readouterr().err
