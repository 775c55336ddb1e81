"""Training from recordings: packing, inflection weights, the stream, BC, PPO with recorded
log-probs, stored encoder features, exact resume and bad inputs."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from torch.distributions import Categorical

from objnav_data.env import EnvConfig
from objnav_data.recording.rollouts import RecordConfig, record
from objnav_train.cli import main as train_main
from objnav_train.config import ReplayConfig, TrainConfig
from objnav_train.ppo import PPOConfig
from objnav_train.bc import inflection_coefficient, inflection_weights
from objnav_train.replay import ReplayStream, Sequence, load_sequence, pack, replay_files
from objnav_train.run import train

QUIET = dict(log=lambda *_: None)


@pytest.fixture(scope="module")
def expert_rec(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "expert"
    record(_record_cfg(out, episodes=10, max_steps=60, seed=3))
    return out


def _record_cfg(out: Path, episodes: int, max_steps: int, seed: int) -> RecordConfig:
    env = EnvConfig(split="train", width=32, height=32, procedural_scenes=1, max_steps=max_steps)
    return RecordConfig(out=str(out), episodes=episodes, seed=seed, env=env)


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


def _bc_cfg(rec: Path, out: Path, steps: int = 1200, batch: int = 200, inflection_weighting: bool = False,
            ) -> TrainConfig:
    replay = ReplayConfig(recordings=(str(rec),), objective="bc", batch=batch, inflection_weighting=inflection_weighting)
    return TrainConfig(out=str(out), source="replay", replay=replay, steps=steps, val_episodes=1, checkpoint_every=2,
                       seed=5, ppo=PPOConfig(num_minibatches=16, lr=1e-3))  # 16 gradient steps per update


def test_bc_loss_decreases_on_expert_recordings(expert_rec, tmp_path):
    cfg = train(_bc_cfg(expert_rec, tmp_path / "bc", inflection_weighting=True), **QUIET)["config"]
    assert cfg.env.width == 32 and cfg.env.procedural_scenes == 1 and cfg.env.max_steps == 60  # from the recording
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
    train(_bc_cfg(expert_rec, tmp_path / "a", steps=400, batch=100), **QUIET)
    half = _bc_cfg(expert_rec, tmp_path / "b", steps=400, batch=100)
    assert train(half, until_update=2, **QUIET)["updates"] == 2  # stops after 2 of 4 updates, checkpointed
    assert torch.load(tmp_path / "b" / "checkpoints" / "latest.pt", weights_only=False)["update"] == 2
    train(half, resume=True, **QUIET)
    a = torch.load(tmp_path / "a" / "checkpoints" / "latest.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "checkpoints" / "latest.pt", weights_only=False)
    assert a["update"] == b["update"] == 4 and a["replay_position"] == b["replay_position"]
    for k in a["agent"]:
        assert torch.equal(a["agent"][k], b["agent"][k]), k


@pytest.fixture(scope="module")
def policy_rec(tmp_path_factory, expert_rec):
    """A checkpoint and a recording of its own episodes with log-probs and values."""
    from objnav_train.cli import load_agent
    from objnav_train.evaluate import evaluate_agent

    root = tmp_path_factory.mktemp("policy")
    train(_bc_cfg(expert_rec, root / "run", steps=200), **QUIET)
    agent, cfg, _ = load_agent(root / "run")
    evaluate_agent(agent, cfg.val_env("train"), episodes=4, seed=1, record=str(root / "rec"))
    return root / "run", root / "rec"


def test_ppo_from_replay_uses_the_recorded_log_probs(policy_rec):
    from objnav_train.cli import load_agent
    from objnav_train.learner import Learner
    from objnav_train.ppo import PPOConfig

    run, rec = policy_rec
    agent, _, _ = load_agent(run)
    seqs = [load_sequence(f) for f in replay_files([str(rec)]).files]
    batch = pack(seqs, agent.cfg.hidden)
    assert batch.logp is not None and batch.values is not None and batch.seq_len == batch.rewards.shape[0]
    with torch.no_grad():  # the learner starts as the recording policy: new log-probs == recorded ones
        logits, _, _ = agent(batch.obs, batch.hidden, batch.starts)
    new = Categorical(logits=logits).log_prob(batch.actions)
    assert float(((new - batch.logp).abs() * batch.mask).max()) < 1e-4
    ppo = PPOConfig(epochs=1, num_minibatches=1)
    out = Learner(agent, ppo, None, np.random.default_rng(0)).ppo_update(batch, 0)  # measured before the step
    assert out["clip_fraction"] == 0.0 and abs(out["approx_kl"]) < 1e-6
    # the same update against behaviour log-probs of log(2) more: every ratio is 0.5, all clipped
    agent, _, _ = load_agent(run)
    batch.logp = batch.logp + float(np.log(2.0))
    out = Learner(agent, ppo, None, np.random.default_rng(0)).ppo_update(batch, 0)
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
    from objnav_train.cli import load_agent

    rec = tmp_path / "rec"
    record(_record_cfg(rec, episodes=2, max_steps=12, seed=4))
    assert train_main(["features", str(rec), "--model", "rgb-resnet18", "--encoder-weights", "random"]) == 0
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
    assert "needs recording directories" in capsys.readouterr().err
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
    # env settings come from the recordings: one given otherwise is refused, not dropped
    for given, said in ((["--size", "64"], "env.width 64: the recordings were made with 32"),
                        (["--reward", "rnd"], "env.reward.scheme 'rnd': the recordings were made with 'sparse'"),
                        (["--set", "env.max_steps=9"], "env.max_steps 9: the recordings were made with 60")):
        assert train_main(["--source", "replay", str(expert_rec), "--objective", "bc", *given,
                           "--out", str(tmp_path / "r")]) == 2
        assert said in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    other = tmp_path / "other"  # frames of another size: refused before the run starts, not in its first batch
    record(replace(_record_cfg(other, episodes=1, max_steps=20, seed=1), env=EnvConfig(
        split="train", width=16, height=16, procedural_scenes=1, max_steps=20)))
    assert train_main(["--source", "replay", str(expert_rec), str(other), "--objective", "bc",
                       "--out", str(tmp_path / "r")]) == 2
    assert "recorded with width 16" in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_a_run_of_one_update_is_drawn(tmp_path):
    """A run stopped after its first update (or a replay run of one pass) has one point a curve: it
    shows as a point in each learner panel, not an empty axis."""
    import pyarrow as pa
    from PIL import Image

    from objnav_train.plots import plot_run

    row = {"env_steps": [1036.0], "replay_pass": [14], "loss_bc": [1.79], "accuracy": [0.38], "entropy": [1.79],
           "learner_samples_per_s": [3761.0]}
    pq.write_table(pa.table(row), tmp_path / "metrics.parquet")
    image = np.asarray(Image.open(plot_run(tmp_path)).convert("RGB")).astype(int)
    h, w, _ = image.shape
    blue = (np.abs(image - (31, 119, 180)).sum(axis=2) < 40)  # matplotlib's tab:blue
    panels = [blue[r * h // 2:(r + 1) * h // 2, c * w // 3:(c + 1) * w // 3] for r in (0, 1) for c in (0, 1, 2)]
    assert [int(p.sum()) > 20 for p in panels] == [False, False, True, True, True, True]  # val panels: no val rows
