import json

import numpy as np
import pytest

from objnav_data.cli.main import main
from objnav_data.dataset.difficulty import assign, count_table, thresholds
from objnav_data.dataset.task import DIFFICULTIES, TARGET_TYPES

from conftest import make_episode, write_split


def test_thresholds_linear_interpolation():
    lengths = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    t = thresholds(lengths)
    assert (t.p20, t.p60) == (2.0, 6.0)
    t = thresholds(np.array([1.0, 2.0, 4.0, 8.0]))  # p20 at rank 0.6, p60 at rank 1.8
    assert t.p20 == pytest.approx(1.6) and t.p60 == pytest.approx(2.0 + 0.8 * 2.0)


def test_bins_closed_on_the_left():
    t = thresholds(np.arange(11.0))
    got = assign(np.array([1.999, 2.0, 5.999, 6.0, 10.0]), t)
    assert got.tolist() == [0, 1, 1, 2, 2]


def test_count_table_has_every_cell():
    counts = count_table(["Mug", "Mug", "Apple"], np.array([0, 2, 2]))
    assert counts["easy"]["Mug"] == 1 and counts["hard"]["Mug"] == 1 and counts["hard"]["Apple"] == 1
    assert all(set(counts[d]) == set(TARGET_TYPES) for d in DIFFICULTIES)
    assert sum(sum(v.values()) for v in counts.values()) == 3


def _json(capsys, argv) -> dict:
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    return json.loads(out)


def test_train_json_schema(robothor_dir, capsys):
    report = _json(capsys, ["splits", str(robothor_dir), "--split", "train", "--json"])
    assert report["split"] == "train" and report["episodes"] == 108000
    assert set(report["thresholds"]) == {"p20", "p60"}
    assert all(isinstance(v, float) for v in report["thresholds"].values())
    assert set(report["counts"]) == {"easy", "medium", "hard"}
    assert all(set(v) == set(TARGET_TYPES) for v in report["counts"].values())
    assert sum(n for per in report["counts"].values() for n in per.values()) == 108000
    # 9,000 episodes per target type (spec section 2)
    assert all(sum(report["counts"][d][t] for d in DIFFICULTIES) == 9000 for t in TARGET_TYPES)
    assert report["thresholds"]["p20"] < report["thresholds"]["p60"]


def test_val_matches_independent_computation(robothor_dir, capsys):
    import gzip

    report = _json(capsys, ["splits", str(robothor_dir), "--split", "val", "--json"])
    assert report["episodes"] == 1800
    lengths, targets = [], []
    for path in sorted((robothor_dir / "val" / "episodes").glob("*.json.gz")):
        for ep in json.load(gzip.open(path)):
            lengths.append(ep["shortest_path_length"])
            targets.append(ep["object_type"])
    lengths = np.array(lengths)
    p20, p60 = np.percentile(lengths, [20, 60])
    assert report["thresholds"] == {"p20": p20, "p60": p60}
    easy_mug = sum(1 for l, t in zip(lengths, targets) if t == "Mug" and l < p20)
    hard_mug = sum(1 for l, t in zip(lengths, targets) if t == "Mug" and l >= p60)
    assert report["counts"]["easy"]["Mug"] == easy_mug and report["counts"]["hard"]["Mug"] == hard_mug


def test_test_split_reports_targets_only(robothor_dir, capsys):
    report = _json(capsys, ["splits", str(robothor_dir), "--split", "test", "--json"])
    assert report["episodes"] == 2040 and report["thresholds"] is None and report["counts"] is None
    assert sum(report["targets"].values()) == 2040
    assert main(["splits", str(robothor_dir), "--split", "test"]) == 0
    assert "has no shortest path lengths" in capsys.readouterr().out


def test_out_writes_csv_and_parquet(tmp_path, capsys):
    import pyarrow.parquet as pq

    eps = [make_episode(i, target=t, length=float(i)) for i, t in enumerate(TARGET_TYPES * 2)]
    write_split(tmp_path / "ds", "train", "FloorPlan_Train1_1", eps)
    assert main(["splits", str(tmp_path / "ds"), "--split", "train", "--out", str(tmp_path / "o")]) == 0
    table = pq.read_table(tmp_path / "o" / "splits_train.parquet")
    assert table.column("difficulty").to_pylist() == ["easy", "medium", "hard"]
    assert sum(table.column("total").to_pylist()) == 24
    csv = (tmp_path / "o" / "splits_train.csv").read_text().splitlines()
    assert csv[0].startswith("difficulty,AlarmClock") and len(csv) == 4
    per_episode = pq.read_table(tmp_path / "o" / "splits_train_episodes.parquet").to_pylist()  # each one's split
    assert [r["episode_id"] for r in per_episode] == [e["id"] for e in eps]
    counts = {d: sum(r["difficulty"] == d for r in per_episode) for d in ("easy", "medium", "hard")}
    assert counts == {row["difficulty"]: row["total"] for row in table.to_pylist()}
    assert all((r["difficulty"] == "easy") == (r["shortest_path_length"] < 5) for r in per_episode)  # p20 of 0..23
