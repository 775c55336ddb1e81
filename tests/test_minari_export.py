"""`objnav-data export DIR --to minari OUT`: the real `minari` package loads and iterates the
dataset, and its episodes equal the recording's (frames, actions, rewards, ends, reward breakdown)."""

import os

import numpy as np
import pytest

from objnav_data.cli.main import main as data_main
from objnav_data.cli.record import main as record_main
from objnav_data.recording.reader import Recording

minari = pytest.importorskip("minari")  # in the dev extra: installed by make test


def test_minari_loads_what_the_recording_holds(tmp_path, capsys):
    rec = tmp_path / "rec"
    assert record_main(["--out", str(rec), "--episodes", "4", "--size", "24", "--split", "val", "--num-scenes", "2",
                        "--max-steps", "40", "--reward", "explore-till-seen-count"]) == 0
    # one episode cut by a "kill": not exported, and said so
    cut = sorted((rec / "episodes").glob("*.mcap"))[0]
    data = cut.read_bytes()
    cut.unlink()
    (rec / "episodes" / f".{cut.name}.part").write_bytes(data[:len(data) * 2 // 3])
    out = tmp_path / "minari"
    assert data_main(["export", str(rec), "--to", "minari", str(out), "--dataset-id", "objnav/test/rec-v0"]) == 0
    assert "3 episodes (1 not exported" in capsys.readouterr().out
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(out)
    try:
        ds = minari.load_dataset("objnav/test/rec-v0")
        episodes = list(ds.iterate_episodes())
    finally:
        os.environ.pop("MINARI_DATASETS_PATH") if old is None else os.environ.__setitem__("MINARI_DATASETS_PATH", old)
    recorded = [ep for ep in Recording(rec).episodes() if not ep.truncated]
    assert ds.total_episodes == len(episodes) == len(recorded) == 3
    assert ds.observation_space["rgb"].shape == (24, 24, 3) and ds.action_space.n == 6
    for got, want in zip(episodes, recorded):
        t = want.n_actions_taken
        assert np.array_equal(got.observations["rgb"], want.frames[:t + 1])  # lossless
        assert np.array_equal(got.actions, want.actions) and np.allclose(got.rewards, want.rewards)
        assert bool(got.terminations[-1]) == (want.summary["ended_by"] == "stop")
        assert bool(got.truncations[-1]) == (want.summary["ended_by"] == "max_steps")
        parts = sum(got.infos[name][1:] for name in ("r_slack", "r_success", "r_geodesic", "r_explore",
                                                      "r_goal_seen", "r_intrinsic"))
        assert np.allclose(parts, got.rewards)  # the breakdown sums to the reward, step by step
        assert np.array_equal(got.infos["x"], want.steps["x"][:t + 1])
    # exporting again over it is refused in one line
    assert data_main(["export", str(rec), "--to", "minari", str(out), "--dataset-id", "objnav/test/rec-v0"]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and err.count("\n") == 1


def test_a_relative_datasets_root_and_a_failed_export(tmp_path, monkeypatch, capsys):
    rec = tmp_path / "rec"
    assert record_main(["--out", str(rec), "--episodes", "2", "--size", "16", "--max-steps", "20"]) == 0
    monkeypatch.chdir(tmp_path)  # OUT relative to the working directory, as typed in a shell
    assert data_main(["export", "rec", "--to", "minari", "out", "--dataset-id", "objnav/test/rel-v0"]) == 0
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "out"))
    assert minari.load_dataset("objnav/test/rel-v0").total_episodes == 2

    def full_disk(*args, **kwargs):
        (tmp_path / "out" / "objnav" / "test" / "full-v0" / "data").mkdir(parents=True)  # what Minari made so far
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(minari, "create_dataset_from_buffers", full_disk)
    assert data_main(["export", "rec", "--to", "minari", "out", "--dataset-id", "objnav/test/full-v0"]) == 1
    assert "No space left" in capsys.readouterr().err
    assert not (tmp_path / "out" / "objnav" / "test" / "full-v0").exists()  # nothing half-written stays
