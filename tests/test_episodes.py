import gzip
import math
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from objnav_data.cli.main import main
from objnav_data.dataset.episodes import episodes_table, load_file, load_split, save_parquet
from objnav_data.errors import DatasetError
from objnav_data.dataset.task import TARGET_TYPES

from conftest import make_episode, write_split


def test_real_val_split_loads_typed(robothor_dir):
    episodes = load_split(robothor_dir, "val")
    assert len(episodes) == 1800
    assert {e.object_type for e in episodes} == set(TARGET_TYPES)
    assert len({e.scene for e in episodes}) == 15
    e = episodes[0]
    assert e.id == "FloorPlan_Val1_1_AlarmClock_0" and e.split == "val"
    assert isinstance(e.shortest_path_length, float) and math.isfinite(e.shortest_path_length)
    assert len(e.shortest_path[0]) == 3 and e.initial_position == (4.75, 0.9009996652603149, -1.5)


def test_real_test_split_has_no_paths(robothor_dir):
    episodes = load_split(robothor_dir, "test")
    assert len(episodes) == 2040
    assert all(e.shortest_path is None and e.shortest_path_length is None for e in episodes)


def test_table_and_parquet_round_trip(robothor_dir, tmp_path):
    episodes = load_split(robothor_dir, "val")
    table = episodes_table(episodes)
    assert table.num_rows == 1800
    path = save_parquet(table, tmp_path / "val.parquet")
    back = pq.read_table(path)
    assert back.equals(table)
    row = back.slice(5, 1).to_pylist()[0]
    ep = episodes[5]
    assert row["id"] == ep.id and row["shortest_path_length"] == ep.shortest_path_length
    assert [(p["x"], p["y"], p["z"]) for p in row["shortest_path"]] == list(ep.shortest_path)
    test_table = episodes_table(load_split(robothor_dir, "test"))
    assert test_table.column("shortest_path").null_count == 2040


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_truncated_gzip_is_one_line_exit_2(tmp_path, capsys):
    path = write_split(tmp_path, "train", "FloorPlan_Train1_1", [make_episode(i) for i in range(50)])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    err = _one_line_error(capsys, ["splits", str(tmp_path), "--split", "train"])
    assert str(path) in err and "gzip" in err


def test_missing_shortest_path_length_names_file_episode_field(tmp_path, capsys):
    eps = [make_episode(i) for i in range(4)]
    del eps[2]["shortest_path_length"]
    path = write_split(tmp_path, "train", "FloorPlan_Train1_1", eps)
    err = _one_line_error(capsys, ["splits", str(tmp_path), "--split", "train", "--json"])
    assert f"{path}: episode 2: field 'shortest_path_length': missing" in err
    assert capsys.readouterr().out == ""


def test_unknown_object_type(tmp_path, capsys):
    eps = [make_episode(0), make_episode(1, target="Banana")]
    write_split(tmp_path, "val", "FloorPlan_Val1_1", eps)
    err = _one_line_error(capsys, ["splits", str(tmp_path), "--split", "val"])
    assert "episode 1: field 'object_type': unknown target type 'Banana'" in err


def test_missing_directory(tmp_path, capsys):
    err = _one_line_error(capsys, ["splits", str(tmp_path / "nope"), "--split", "train"])
    assert "dataset directory not found" in err and "objnav-data fetch robothor-2021" in err


def test_missing_split_lists_present_splits(tmp_path, capsys):
    write_split(tmp_path, "val", "FloorPlan_Val1_1", [make_episode()])
    err = _one_line_error(capsys, ["splits", str(tmp_path), "--split", "train"])
    assert "splits present: val" in err


def test_the_folder_above_the_dataset_names_the_dataset(tmp_path, capsys):
    """The challenge's download keeps its splits under dataset/: pointed one folder too high, the
    error names the folder to pass."""
    write_split(tmp_path / "dataset", "val", "FloorPlan_Val1_1", [make_episode()])
    err = _one_line_error(capsys, ["splits", str(tmp_path), "--split", "val"])
    hint = f"splits present: none ({tmp_path / 'dataset'} holds split 'val': pass that directory)"
    assert err.rstrip().endswith(hint)


@pytest.mark.parametrize(
    "field,value,problem",
    [
        ("shortest_path_length", float("nan"), "finite"),
        ("initial_horizon", True, "expected a number, got bool"),
        ("initial_position", {"x": 1.0, "y": 0.9}, "missing coordinate 'z'"),
        ("shortest_path", [], "non-empty list"),
        ("shortest_path_length", -1.0, "negative"),
        ("id", "", "non-empty string"),
    ],
)
def test_bad_field_values(tmp_path, field, value, problem):
    ep = make_episode()
    ep[field] = value
    path = write_split(tmp_path, "train", "FloorPlan_Train1_1", [ep])
    with pytest.raises(DatasetError, match=problem) as info:
        load_file(path, "train")
    assert f"episode 0: field '{field}'" in str(info.value)


def test_not_a_list(tmp_path):
    path = tmp_path / "train" / "episodes" / "x.json.gz"
    path.parent.mkdir(parents=True)
    with gzip.open(path, "wt") as f:
        f.write('{"id": 1}')
    with pytest.raises(DatasetError, match="expected a JSON list"):
        load_file(path, "train")


def test_console_script_exit_status(tmp_path):
    """The installed entry point itself: exit 2, one line, no traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "objnav_data.cli", "splits", str(tmp_path / "missing")],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_default_dataset_dir_finds_the_shared_copy_beside_the_repository(monkeypatch):
    from objnav_data.dataset.episodes import default_dataset_dir

    repo = Path(__file__).resolve().parents[1]
    shared = repo.parent / "shared" / "robothor-2021" / "dataset"
    if not (shared / "val" / "episodes").is_dir() or (repo / "data" / "robothor-2021" / "val").is_dir():
        pytest.skip("no ../shared copy of the episodes beside this checkout (or a fetched one in data/)")
    monkeypatch.delenv("OBJNAV_ROBOTHOR_DIR", raising=False)
    assert default_dataset_dir() == shared
