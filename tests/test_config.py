"""Run configuration: YAML, flags and `--set KEY=VALUE` overrides."""

import pytest

from objnav_data.errors import ObjnavError
from objnav_train.cli import main as train_main
from objnav_train.config import TrainConfig, with_settings


def test_set_overrides_any_field_with_its_type():
    cfg = with_settings(TrainConfig(), ["n_actions=4", "ppo.entropy_coef=0.05", "ppo.lr=1e-4",
                                        "difficulties=[easy, medium]", "ppo.normalize_advantages=true",
                                        "ppo.clip=1", "init=runs/bc"])
    assert cfg.n_actions == 4 and cfg.difficulties == ("easy", "medium") and cfg.init == "runs/bc"
    assert cfg.ppo.entropy_coef == 0.05 and cfg.ppo.lr == 1e-4 and cfg.ppo.normalize_advantages is True
    assert isinstance(cfg.ppo.clip, float) and cfg.ppo.clip == 1.0
    assert with_settings(cfg, []) == cfg


@pytest.mark.parametrize("item, message", [
    ("n_actions", "expected KEY=VALUE"),
    ("stepz=10", "unknown key 'stepz'"),
    ("ppo.entropy=0.1", "unknown key 'ppo.entropy'"),
    ("steps.x=1", "not a config section"),
    ("steps=many", "takes a int"),
    ("ppo.lr=true", "takes a float"),
    ("workers=2.5", "takes a int"),
    ("ppo.normalize_advantages=1", "takes a bool"),
    ("workers=[1, 2", "not a YAML value"),
])
def test_set_rejects_bad_items(item, message):
    with pytest.raises(ObjnavError, match=message):
        with_settings(TrainConfig(), [item])


def test_set_on_the_command_line_exits_2_on_bad_input(capsys):
    assert train_main(["--set", "ppo.entropy=0.1"]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'ppo.entropy'" in err and "entropy_coef" in err and "Traceback" not in err
