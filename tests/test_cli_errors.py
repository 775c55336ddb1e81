"""Bad input across the CLI surface: every case gives exit 2 and one line on stderr (what, where,
how to fix), before any work starts; no traceback, no silent acceptance, nothing left behind.

Not covered here: unreadable files (the tests run as root, whom permissions do not stop) and a
full disk (no small file system to fill without privileges)."""

import contextlib
import gzip
import io
import json
import traceback
from pathlib import Path

import pytest

from objnav_data.cli.main import main as data_main
from objnav_data.cli.record import main as record_main
from objnav_train.cli import main as train_main
from viewers.cli import main as view_main

MAINS = {"objnav-data": data_main, "objnav-record": record_main, "objnav-train": train_main, "objnav-view": view_main}
YAML = {"steps_abc.yaml": 'steps: "abc"\n', "workers.yaml": "workers: 2.5\n", "ppo5.yaml": "ppo: 5\n",
        "ppolots.yaml": 'ppo: {entropy_coef: "lots"}\n', "malformed.yaml": "steps: [1,\n",
        "pytag.yaml": 'steps: !!python/object/apply:os.system ["echo hi"]\n', "bin.yaml": "\x00\x01\x02\xff"}


def _episode(i: int, scene: str = "FloorPlan_Train1_1", **changes) -> dict:
    e = {"id": f"{scene}_Mug_{i}", "scene": scene, "object_type": "Mug",
         "initial_position": {"x": 1.0, "y": 0.9, "z": -1.0}, "initial_orientation": 90, "initial_horizon": 30,
         "shortest_path": [{"x": 1.0, "y": 0.0, "z": -1.0}, {"x": 3.0, "y": 0.0, "z": -1.0}],
         "shortest_path_length": 2.0}
    e.update(changes)
    return e


DATASETS = {"good": [_episode(0)], "empty": [], "bigx": [_episode(0, initial_position={"x": 1e12, "y": 0.9, "z": -1.0})],
            "bigl": [_episode(0, shortest_path_length=1e300)], "bigh": [_episode(0, initial_horizon=1e9)],
            "dups": [_episode(0), _episode(0)], "otherscene": [_episode(0, scene="FloorPlan_Train2_1")]}

CASES = [  # (program, arguments with {w} the work directory, {f} an episode file)
    ("objnav-train", "--reward shiny --steps 64"),
    *[("objnav-train", f"--config {{w}}/{name}") for name in YAML],
    ("objnav-train", "--config {w}/nonexistent.yaml"),
    ("objnav-train", "--set steps=null"), ("objnav-train", "--set ppo.lr=-1"), ("objnav-train", "--set ppo.lr=.nan"),
    ("objnav-train", "--set ppo.epochs=0"), ("objnav-train", "--set ppo.clip=2"), ("objnav-train", "--set nosuch=3"),
    ("objnav-train", "--set env.visibility_distance=-1"), ("objnav-train", "--set ppo.gamma=1.5"),
    ("objnav-train", "--set model.hidden=0"), ("objnav-train", "--checkpoint-every 0"),
    ("objnav-train", "--num-minibatches 0"), ("objnav-train", "--initial-stop-prob nan"),
    ("objnav-train", "--steps 0"), ("objnav-train", "--workers 0"), ("objnav-train", "--size 7"),
    ("objnav-train", "--seed -3"), ("objnav-train", "--rollout 0"), ("objnav-train", "--val-episodes 0 --steps 64"),
    ("objnav-train", "--until-update 0"),
    ("objnav-train", "--init {w}/fake.pt --steps 64 --out {w}/o1"),
    ("objnav-train", "--encoder-weights {w}/fake.pt --model rgb-resnet18 --steps 64 --out {w}/o2"),
    ("objnav-train", "--out {w}/afile --steps 64"), ("objnav-train", "--record {w}/afile --steps 64 --out {w}/o3"),
    ("objnav-train", "--resume {w}/run2"), ("objnav-train", "--source replay"),
    ("objnav-train", "--source replay {w}/adir"),
    ("objnav-train", "eval {w}/fake.pt"), ("objnav-train", "eval {w}/fake.pt --episodes 0"),
    ("objnav-train", "eval {w}/rec"), ("objnav-train", "plot {w}/run"), ("objnav-train", "features {w}/adir --batch 0"),
    ("objnav-record", "--seed -1 --out {w}/r1"), ("objnav-record", "--max-steps 0 --out {w}/r2"),
    ("objnav-record", "--max-steps -4 --out {w}/r3"), ("objnav-record", "--size 7 --out {w}/r4"),
    ("objnav-record", "--out {w}/afile"), ("objnav-record", "--out /proc/nope/r"),
    ("objnav-record", "--out {w}/rec"), ("objnav-record", "--dataset {w}/bigx --split train --out {w}/r5"),
    ("objnav-record", "--dataset {w}/bigh --split train --out {w}/r8"),
    ("objnav-record", "--episodes 0 --out {w}/r6"), ("objnav-record", "--policy shiny --out {w}/r7"),
    ("objnav-data", "splits {w}/good --out {w}/afile/x"), ("objnav-data", "splits {w}/good --out /proc/nope/x"),
    *[("objnav-data", f"splits {{w}}/{name} --split {split}") for name in DATASETS if name != "good"
      for split in ("train", "val")],
    ("objnav-data", "splits {w}/nonexistent"), ("objnav-data", "splits {w}/good --split nosuch"),
    ("objnav-data", "lengths {w}/empty --out {w}/l.png"), ("objnav-data", "lengths {w}/good --out {w}/x.xyz"),
    ("objnav-data", "lengths {w}/good --out {w}/adir"), ("objnav-data", "lengths {w}/good --out /proc/nope/l.png"),
    ("objnav-data", "sim-check {w}/bigx"), ("objnav-data", "sim-check {w}/good --scenes FloorPlan_Nope"),
    ("objnav-data", "sim-check {w}/good --tolerance -1"), ("objnav-data", "sim-check {w}/good --tolerance nan"),
    ("objnav-data", "verify {w}/adir"), ("objnav-data", "repair {w}/adir"), ("objnav-data", "index {w}/adir"),
    ("objnav-data", "verify {w}/afile"), ("objnav-data", "nosuch"),
    ("objnav-data", "steps {w}/adir --out {w}/s.parquet"), ("objnav-data", "steps {w}/rec --out {w}/adir"),
    ("objnav-data", "steps {w}/rec --out {w}/x.xyz"), ("objnav-data", "steps {w}/rec --out /proc/nope/s.parquet"),
    ("objnav-data", "export {w}/adir --to minari {w}/m"), ("objnav-data", "export {w}/rec --to minari {w}/afile"),
    ("objnav-data", "export {w}/rec --to hdf5 {w}/m"),
    ("objnav-data", "steps {w}/rec --out {w}/rec/index.parquet"),
    ("objnav-data", "steps {w}/rec --out {w}/rec/episodes/s.parquet"),
    ("objnav-data", "export {w}/rec --to minari {w}/rec"),
    ("objnav-data", "export {w}/rec --to minari {w}/rec/episodes/m"),
    ("objnav-data", "generate --scenes 1 --out {w}/afile"),
    ("objnav-data", "generate --scenes 1 --splits val --out {w}/gen"),
    ("objnav-view", "{w}/nonexistent.mcap"), ("objnav-view", "{w}/fake.pt"), ("objnav-view", "{w}/rec --limit 0"),
    ("objnav-view", "{w}/rec --limit -2"), ("objnav-view", "{w}/rec --limit abc"), ("objnav-view", "{f} --episode nosuch"),
    ("objnav-view", "{w}/rec --web-port 99999"), ("objnav-view", "{w}/rec --save {w}/adir"),
    ("objnav-view", "{w}/rec --save /proc/nope/x.rrd"), ("objnav-view", "{w}/rec --save {w}/x.xyz"),
    ("objnav-view", "{w}/rec --png {w}/x.xyz"), ("objnav-view", "{w}/rec --png {w}/afile/x.png"),
    ("objnav-view", "{w}/adir --overview --png {w}/o.png"),
    ("objnav-view", "{w}/rec --difficulty extreme --png {w}/d.png"),
    ("objnav-view", "{w}/rec/episodes --png {w}/e.png"), ("objnav-data", "verify {w}/rec/episodes"),
    ("objnav-view", "{w}/x.rrd --png {w}/r.png"),
]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> tuple[Path, Path]:
    w = tmp_path_factory.mktemp("bad")
    (w / "afile").write_text("x")
    (w / "adir").mkdir()
    for name, text in YAML.items():
        (w / name).write_text(text)
    (w / "fake.pt").write_text("not torch")
    (w / "x.rrd").write_bytes(b"RRF2" + bytes(64))  # a Rerun file given where an episode is wanted
    (w / "run").mkdir()
    (w / "run" / "metrics.parquet").write_text("garbage")
    (w / "run2" / "checkpoints").mkdir(parents=True)
    (w / "run2" / "checkpoints" / "latest.pt").write_text("garbage")
    for name, episodes in DATASETS.items():
        for split in ("train", "val"):
            folder = w / name / split / "episodes"
            folder.mkdir(parents=True)
            with gzip.open(folder / "FloorPlan_Train1_1.json.gz", "wt") as f:  # otherscene's names another
                json.dump(episodes, f)
    assert record_main(["--out", str(w / "rec"), "--episodes", "2", "--size", "16"]) == 0
    # a generated split, which another run must not mix new scene files into
    (w / "gen" / "val" / "episodes").mkdir(parents=True)
    with gzip.open(w / "gen" / "val" / "episodes" / "Procedural_Val1.json.gz", "wt") as f:
        json.dump([_episode(0, scene="Procedural_Val1")], f)
    return w, sorted((w / "rec" / "episodes").glob("*.mcap"))[0]


def _run(program: str, argv: list[str]) -> tuple[object, list[str]]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = MAINS[program](argv)
        except SystemExit as exc:
            rc = exc.code
        except BaseException:  # noqa: BLE001 - a traceback is the failure this test looks for
            rc = "traceback: " + traceback.format_exc().strip().splitlines()[-1]
    lines = [line for line in err.getvalue().splitlines() if line.strip() and not line.startswith("recording:")]
    return rc, lines


@pytest.mark.parametrize("program,args", CASES, ids=[f"{p} {a}" for p, a in CASES])
def test_bad_input_is_one_line_and_exit_2(work, program, args):
    w, f = work
    before = {p for p in w.rglob("*")}
    argv = args.format(w=w, f=f).split()
    rc, lines = _run(program, argv)
    assert rc == 2, f"exit {rc}, stderr {lines[-3:]}"
    assert len(lines) == 1 and lines[0].startswith(program), lines
    assert "Traceback" not in lines[0]
    left = {p for p in w.rglob("*")} - before
    assert not left, f"left behind: {sorted(map(str, left))[:5]}"


@pytest.mark.parametrize("writer", ["inline", "thread"])
def test_a_full_disk_while_recording_is_one_line_and_keeps_finished_episodes(tmp_path, monkeypatch, capsys, writer):
    """ENOSPC from the writer's writev after a few episodes: one line, exit 1, the finished ones intact
    (with the writer thread too: its error is raised in the stepping thread)."""
    import errno
    import os as _os

    from objnav_data.recording.reader import read_episode

    real, calls = _os.writev, {"n": 0}

    def writev(fd, parts):
        calls["n"] += 1
        if calls["n"] > 60:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, parts)

    monkeypatch.setattr("objnav_data.recording.mcap_write.os.writev", writev)
    out = tmp_path / "full"
    rc = record_main(["--out", str(out), "--episodes", "30", "--size", "16", "--policy", "expert", "--writer", writer])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and not line.startswith("recording:")]
    assert rc == 1 and len(err) == 1 and "No space left on device" in err[0] and "Traceback" not in err[0]
    done = sorted((out / "episodes").glob("*.mcap"))
    assert done and all(read_episode(p, frames=False).integrity == "complete" for p in done)


def test_near_misses_say_what_to_pass(work):
    w, _ = work
    rc, lines = _run("objnav-view", [str(w / "rec" / "episodes"), "--png", str(w / "e.png")])
    assert rc == 2 and lines[0].endswith(f"the episode folder of the recording {w / 'rec'}; pass the recording itself")
    rc, lines = _run("objnav-view", [str(w / "x.rrd"), "--png", str(w / "r.png")])
    assert rc == 2 and lines[0].endswith(f"a Rerun recording, not an episode file; open it with `rerun {w / 'x.rrd'}`")
