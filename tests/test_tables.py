"""Tables that join: ids unique across recordings, NULL for what a step or episode lacks, an ordered
difficulty, and the data/README.md query cookbook run as written with DuckDB and polars."""

import os
import re
from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from objnav_data.cli.main import main as data_main
from objnav_data.cli.record import main as record_main

README = Path(__file__).resolve().parents[1] / "data" / "README.md"


@pytest.fixture(scope="module")
def two(tmp_path_factory) -> Path:
    """rec_a (expert) and rec_b (random): the same seed, so their record ids collide."""
    root = tmp_path_factory.mktemp("tables")
    for name, policy in (("rec_a", "expert"), ("rec_b", "random")):
        assert record_main(["--out", str(root / name), "--episodes", "12", "--size", "16", "--policy", policy,
                            "--split", "val", "--num-scenes", "2", "--max-steps", "80"]) == 0
        assert data_main(["steps", str(root / name), "--out", str(root / name / "steps.parquet")]) == 0
    return root


def blocks(kind: str) -> dict[str, str]:
    text = README.read_text()
    found = re.findall(rf"```{kind}\n(.*?)```", text, re.S)
    out = {}
    for body in found:
        m = re.match(r"(?:--|#) cookbook: (\w+)", body)
        if m:
            out[m.group(1)] = body
    return out


def test_ids_unique_across_recordings(two):
    a, b = (pq.read_table(two / r / "index.parquet") for r in ("rec_a", "rec_b"))
    assert set(a.column("record_id").to_pylist()) == set(b.column("record_id").to_pylist())  # they do collide
    assert not set(a.column("episode_uid").to_pylist()) & set(b.column("episode_uid").to_pylist())
    assert a.column("recording_id").unique().to_pylist() != b.column("recording_id").unique().to_pylist()
    steps = pa.concat_tables([pq.read_table(two / r / "steps.parquet") for r in ("rec_a", "rec_b")],
                             promote_options="default")
    con = duckdb.connect()
    con.register("steps", steps)
    con.register("idx", pa.concat_tables([a, b]))
    joined = con.sql("SELECT count(*) FROM steps JOIN idx USING (episode_uid)").fetchall()[0][0]
    assert joined == steps.num_rows  # one index row per step's episode: no doubling


def test_nulls_terminal_rows_and_types(two):
    steps = pq.read_table(two / "rec_a" / "steps.parquet")
    terminal = steps.column("terminal")
    assert pc.sum(terminal).as_py() == 12  # one final observation per episode
    assert steps.filter(terminal).column("action").null_count == 12
    assert steps.filter(terminal).column("action_name").null_count == 12
    assert steps.column("log_prob").null_count == steps.num_rows  # a scripted policy: no log-probs, not 0.0
    assert steps.column("rnd_error").null_count == steps.num_rows  # no RND in this scheme
    assert pa.types.is_timestamp(steps.schema.field("log_time").type)
    for table in (steps, pq.read_table(two / "rec_a" / "index.parquet")):
        field = table.schema.field("difficulty").type
        assert pa.types.is_dictionary(field) and field.ordered
        assert table.column("difficulty").combine_chunks().dictionary.to_pylist() == ["easy", "medium", "hard"]
    for col in ("split", "difficulty", "policy", "episode_uid", "recording_id"):
        assert col in steps.column_names


def test_truncated_episodes_have_null_spl(two, tmp_path):
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(two / "rec_a", rec)
    longest = max((rec / "episodes").glob("*.mcap"), key=lambda p: p.stat().st_size)
    data = longest.read_bytes()
    longest.unlink()
    (rec / "episodes" / f".{longest.name}.part").write_bytes(data[:len(data) // 2])
    assert data_main(["repair", str(rec)]) == 0
    index = pq.read_table(rec / "index.parquet")
    cut = index.filter(pc.equal(index.column("status"), "truncated"))
    assert cut.num_rows == 1 and cut.column("spl").null_count == 1


def test_the_cookbook_runs_as_written(two):
    sql, py = blocks("sql"), blocks("python")
    assert set(sql) == {"success_per_target", "path_length_per_difficulty", "failed_move_rate"} and "polars" in py
    index = pa.concat_tables([pq.read_table(two / r / "index.parquet") for r in ("rec_a", "rec_b")])
    done = index.filter(pc.equal(index.column("status"), "complete"))
    cwd = os.getcwd()
    os.chdir(two)
    try:
        got = {name: duckdb.sql(query).fetchall() for name, query in sql.items()}
        scope: dict = {}
        exec(py["polars"], scope)
    finally:
        os.chdir(cwd)
    # success per target, by hand
    rows = done.to_pylist()
    targets = sorted({r["target"] for r in rows})
    expect = [(t, sum(r["target"] == t for r in rows), sum(r["success"] for r in rows if r["target"] == t)
               / sum(r["target"] == t for r in rows)) for t in targets]
    assert [(t, n, pytest.approx(s)) for t, n, s in expect] == got["success_per_target"]
    assert [tuple(r.values()) for r in scope["success_per_target"].to_dicts()] == [
        (t, n, pytest.approx(s)) for t, n, s in expect]
    # difficulty in its order, not alphabetical
    order = [d for d, _, _ in got["path_length_per_difficulty"]]
    assert order == [d for d in ("easy", "medium", "hard") if d in order] and len(order) >= 2
    assert [r["difficulty"] for r in scope["path_length_per_difficulty"].to_dicts()] == order
    # failed moves: rates, and polars agrees with DuckDB on them
    rates = {(p, s): r for p, s, _, r in got["failed_move_rate"]}
    assert rates and all(0.0 <= r <= 1.0 for r in rates.values())
    assert [tuple(r.values())[:3] for r in scope["failed_move_rate"].to_dicts()] == [
        row[:3] for row in got["failed_move_rate"]]
