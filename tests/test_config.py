"""Run and recording configuration: one typed tree (env with its reward, model, PPO, replay),
YAML sections, flags derived from the fields, `--set KEY=VALUE`, and one-line errors."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from objnav_data.cli.record import main as record_main
from objnav_data.recording import Recording
from objnav_data.typed_config import ConfigError, with_settings
from objnav_train.cli import main as train_main
from objnav_train.config import TrainConfig, load_config


def test_set_overrides_any_field_with_its_type():
    cfg = with_settings(TrainConfig(), ["env.n_actions=4", "ppo.entropy_coef=0.05", "ppo.lr=1e-4",
                                        "env.difficulties=[easy, medium]", "ppo.normalize_advantages=true",
                                        "ppo.clip=1", "init=runs/bc", "reward.r_expl=7", "model.hidden=128",
                                        "steps=1e6"])
    assert cfg.env.n_actions == 4 and cfg.env.difficulties == ("easy", "medium") and cfg.init == "runs/bc"
    assert cfg.ppo.entropy_coef == 0.05 and cfg.ppo.lr == 1e-4 and cfg.ppo.normalize_advantages is True
    assert isinstance(cfg.ppo.clip, float) and cfg.ppo.clip == 1.0
    assert cfg.env.reward.r_expl == 7.0 and cfg.model.hidden == 128 and cfg.steps == 1_000_000
    assert with_settings(cfg, []) == cfg


def test_a_new_scheme_takes_its_own_coefficients_then_the_given_ones():
    cfg = with_settings(TrainConfig(), ["reward.scheme=explore-till-seen", "reward.r_goal_seen=4"])
    assert cfg.env.reward.r_expl == 25.0 and cfg.env.reward.r_goal_seen == 4.0  # area scheme's r_expl, then ours
    assert with_settings(cfg, ["env.reward=sparse"]).env.reward.r_expl == 5.0


def test_sections_start_from_the_runs_defaults(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("env:\n  procedural_scenes: 2\nreward:\n  scheme: explore-till-seen-count\n  r_expl: 7\n"
                    "model: cnn\n")
    cfg = load_config(path)
    assert cfg.env.width == 64 and cfg.env.procedural_scenes == 2  # the run's 64x64, not EnvConfig's 224
    assert cfg.env.reward.scheme == "explore-till-seen-count" and cfg.env.reward.r_expl == 7.0
    assert cfg.model.name == "cnn" and cfg.env.seed == cfg.seed


@pytest.mark.parametrize("item, message", [
    ("n_actions", "expected KEY=VALUE"),
    ("stepz=10", "stepz: --set 'stepz=10': unknown key; known: out, source, steps"),
    ("ppo.entropy=0.1", "ppo.entropy: --set 'ppo.entropy=0.1': unknown key; known: lr"),
    ("steps.x=1", "not a config section"),
    ("steps=many", "steps: takes a whole number, got 'many'"),
    ("ppo.lr=true", "ppo.lr: takes a finite number, got True"),
    ("ppo.lr=.nan", "ppo.lr: takes a finite number"),
    ("ppo.lr=-1", "ppo.lr: must be positive, got -1.0"),
    ("ppo.epochs=0", "ppo.epochs: must be at least 1, got 0"),
    ("workers=2.5", "workers: takes a whole number, got 2.5"),
    ("steps=null", "steps: takes a whole number, got None"),
    ("ppo=5", "ppo: takes a mapping of keys to values, got 5"),
    ("checkpoint_every=0", "checkpoint_every: must be at least 1"),
    ("ppo.num_minibatches=0", "ppo.num_minibatches: must be at least 1"),
    ("ppo.normalize_advantages=1", "takes true or false"),
    ("workers=[1, 2", "not a YAML value"),
    ("reward.scheme=shiny", "env.reward.scheme: unknown reward scheme 'shiny'; known: baseline"),
    ("reward.r_expl=lots", "env.reward.r_expl: takes a finite number, got 'lots'"),
    ("model.name=bogus", "model.name: unknown model 'bogus'"),
    ("env.n_actions=5", "env.n_actions: must be 6 or 4, got 5"),
])
def test_set_rejects_bad_items(item, message):
    with pytest.raises(ConfigError) as err:
        with_settings(TrainConfig(), [item])
    assert message in str(err.value)


@pytest.mark.parametrize("argv, message", [
    (["--reward", "bogus"], "env.reward.scheme: unknown reward scheme 'bogus'"),
    (["--model", "bogus"], "model.name: unknown model 'bogus'"),
    (["--steps", "abc"], "steps: takes a whole number, got 'abc'"),
    (["--set", "ppo.entropy=0.1"], "unknown key; known: lr, lr_end"),
    (["--bogus-flag"], "unrecognized arguments: --bogus-flag"),
    (["--replay", "rec"], "unrecognized arguments: --replay "),  # not --replay-batch, abbreviated
    (["--until-update", "0"], "--until-update 0: must be at least 1"),
])
def test_train_command_line_errors_are_one_line_exit_2(argv, message, capsys):
    assert train_main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("text, message", [
    ("stepz: 10\n", "stepz: unknown key"),
    ("steps: abc\n", "steps: takes a whole number, got 'abc'"),
    ("workers: 2.5\n", "workers: takes a whole number, got 2.5"),
    ("ppo: 5\n", "ppo: takes a mapping"),
    ("ppo: {entropy_coef: lots}\n", "ppo.entropy_coef: takes a finite number, got 'lots'"),
    ("env: {reward: {scheme: sparse, r_sucess: 3}}\n", "env.reward.r_sucess: unknown key"),
    ("reward: shiny\n", "env.reward.scheme: unknown reward scheme 'shiny'"),
    ("steps: [1\n", "not a YAML config at line"),
    ("!!python/object:os.system {}\n", "not a YAML config"),
    ("- 1\n- 2\n", "a config is a YAML mapping"),
])
def test_yaml_errors_are_one_line_exit_2(tmp_path, text, message, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert train_main(["--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81" * 10)
    assert train_main(["--config", str(binary)]) == 2
    assert "not a YAML config" in capsys.readouterr().err


def _explore_matches(directory, r_expl: float) -> int:
    """Steps whose exploration term is r_expl / (N(x) n_grid), checked; how many there were."""
    n = 0
    for ep in Recording(directory).episodes(frames=False):
        s = ep.steps
        acted = s["action"] >= 0
        explore, bonus = s["r_explore"][acted], s["count_bonus"][acted]
        paid = explore != 0
        assert np.allclose(explore[paid], r_expl * bonus[paid])
        n += int(paid.sum())
    return n


def test_reward_coefficients_reach_the_recorded_rewards(tmp_path):
    out = tmp_path / "rec"
    assert record_main(["--out", str(out), "--policy", "random", "--episodes", "3", "--size", "32", "--num-scenes",
                        "1", "--max-steps", "20", "--reward", "explore-till-seen-count", "--set", "reward.r_expl=7"]) == 0
    assert Recording(out).meta["config"]["env"]["reward"]["r_expl"] == 7.0
    assert _explore_matches(out, 7.0) > 0
    assert record_main(["--out", str(tmp_path / "x"), "--reward", "bogus"]) == 2


def test_yaml_reward_section_reaches_config_and_rewards_of_a_training_run(tmp_path):
    cfg = tmp_path / "run.yaml"
    cfg.write_text("steps: 32\nworkers: 2\nrollout: 16\nval_episodes: 2\nenv: {width: 32, height: 32, "
                   "procedural_scenes: 1, episodes_per_scene: 12, max_steps: 20}\n"
                   "reward: {scheme: explore-till-seen-count, r_expl: 11}\nppo: {num_minibatches: 2}\n")
    run, rec = tmp_path / "run", tmp_path / "rec"
    assert train_main(["--config", str(cfg), "--out", str(run), "--record", str(rec)]) == 0
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["env"]["reward"] == {**saved["env"]["reward"], "scheme": "explore-till-seen-count", "r_expl": 11.0}
    assert load_config(run / "config.yaml") == load_config(run / "config.yaml")
    assert _explore_matches(rec, 11.0) > 0


def test_precision_auto_is_the_cpu_default_a_run_saves_what_it_took_and_old_runs_resume_in_float32(
        tmp_path, monkeypatch):
    """The CPU default's `model.precision: auto` is bfloat16 where the CPU runs it natively, else float32;
    a run's config.yaml and checkpoints hold the one it took. A run saved before the key existed
    resumes in float32, and a checkpoint never resumes in another precision than it trained in."""
    import torch

    from objnav_data.errors import ObjnavError
    from objnav_train import models
    from objnav_train.config import with_precision_resolved
    from objnav_train.run import train

    cpu = load_config("configs/cnn-cpu.yaml")
    assert cpu.model == TrainConfig().model and cpu.ppo == TrainConfig().ppo and cpu.model.precision == "auto"
    assert load_config("configs/task-easy4.yaml").model.precision == "float32"  # the study's runs
    for native, took in ((True, "bfloat16"), (False, "float32")):
        monkeypatch.setattr(models, "native_bf16", lambda native=native: native)
        assert with_precision_resolved(TrainConfig()).model.precision == took
        assert models.make_agent(TrainConfig().model).bf16 is (took == "bfloat16")
    small = ["--workers", "2", "--rollout", "8", "--size", "32", "--checkpoint-every", "1", "--val-episodes", "1",
             "--set", "env.procedural_scenes=1", "--set", "env.episodes_per_scene=12", "--set", "env.max_steps=20"]
    run = tmp_path / "run"
    assert train_main(["--out", str(run), "--steps", "32", *small]) == 0  # auto, on a CPU without native bf16
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["model"]["precision"] == "float32"
    ckpt = torch.load(run / "checkpoints" / "latest.pt", weights_only=False)
    assert ckpt["model"]["config"]["precision"] == "float32"

    monkeypatch.setattr(models, "native_bf16", lambda: True)  # where auto now means bfloat16
    del saved["model"]["precision"]  # a run saved before the key existed
    saved["steps"] = 48
    (run / "config.yaml").write_text(yaml.safe_dump(saved))
    assert train_main(["--resume", str(run)]) == 0  # in float32, as it trained
    assert torch.load(run / "checkpoints" / "latest.pt", weights_only=False)["update"] == 3
    assert yaml.safe_load((run / "config.yaml").read_text())["model"]["precision"] == "float32"  # said now
    cfg = load_config(run / "config.yaml")
    cfg = replace(cfg, steps=64, model=replace(cfg.model, precision="bfloat16"))
    with pytest.raises(ObjnavError, match="trained in float32, the config asks for bfloat16"):
        train(cfg, resume=True, log=lambda *_: None)
    assert yaml.safe_load((run / "config.yaml").read_text())["model"]["precision"] == "float32"  # left as it was
