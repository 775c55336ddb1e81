"""The layout redesign changed no behaviour: the same seeds give the same recorded episodes (every
decoded value) and the same trained weights and losses, bit for bit, as the code before it.

`tests/data/behaviour_digests.json` was written by the code before the redesign from exactly
these commands (the pre-redesign spelling of the flags, e.g. `--set procedural_scenes=1` where
these say `--set env.procedural_scenes=1`); see `behaviour_digest.py` for what is digested.
"""

import json
from pathlib import Path

import pytest

from behaviour_digest import recording_digest, run_digest
from objnav_data.cli.record import main as record_main
from objnav_train.cli import main as train_main

EXPECTED = json.loads((Path(__file__).parent / "data" / "behaviour_digests.json").read_text())
RECORD = ["--episodes", "3", "--size", "32", "--num-scenes", "2", "--split", "val", "--seed", "3", "--max-steps", "60"]
LIVE = ["--workers", "2", "--rollout", "16", "--size", "32", "--checkpoint-every", "1", "--val-episodes", "4",
        "--num-minibatches", "2", "--seed", "7", "--set", "env.procedural_scenes=1", "--set", "env.episodes_per_scene=12",
        "--set", "env.max_steps=40"]
REPLAY = ["--replay-batch", "32", "--val-episodes", "4", "--num-minibatches", "2", "--seed", "7", "--checkpoint-every",
          "1"]


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("digests")
    assert record_main(["--out", str(d / "rec_expert"), "--policy", "expert", *RECORD,
                        "--reward", "explore-till-seen-count"]) == 0
    assert record_main(["--out", str(d / "rec_random"), "--policy", "random", *RECORD, "--reward", "baseline",
                        "--image-codec", "png"]) == 0
    assert train_main([*LIVE, "--out", str(d / "live"), "--steps", "96", "--record", str(d / "rec_live"),
                       "--reward", "explore-till-seen-count"]) == 0
    assert train_main([*LIVE, "--out", str(d / "rnd"), "--steps", "64", "--reward", "rnd-till-seen"]) == 0
    assert train_main(["--source", "replay", str(d / "rec_live"), "--objective", "ppo", "--out", str(d / "replay_ppo"),
                       "--steps", "64", *REPLAY]) == 0
    assert train_main(["--source", "replay", str(d / "rec_expert"), "--objective", "bc", "--inflection-weighting",
                       "--out", str(d / "replay_bc"), "--steps", "64", *REPLAY]) == 0
    return d


@pytest.mark.parametrize("name", ["rec_expert", "rec_random", "rec_live"])
def test_recordings_unchanged(made, name):
    assert recording_digest(made / name) == EXPECTED[name]


@pytest.mark.parametrize("name", ["live", "rnd", "replay_ppo", "replay_bc"])
def test_trained_weights_and_losses_unchanged(made, name):
    assert run_digest(made / name) == EXPECTED[name]
