"""objnav-view: .rrd contents through Rerun's own query API, PNG figures, real viewer screenshots."""

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from objnav_data.cli.record import main as record_main
from objnav_data.recording.writer import RecorderOptions, RecordingWriter
from objnav_data.env import make_env
from objnav_data.env.policies import ExpertPolicy
from system_tools import WEB, needs, node_package
from viewers.cli import main as view_main, rerun_cli



def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("view")
    for policy in ("expert", "random"):
        assert record_main(["--out", str(root / policy), "--episodes", "2", "--size", "64", "--num-scenes", "1",
                            "--policy", policy, "--max-steps", "120", "--seed", "3"]) == 0
    return root


def test_save_rrd_verified_and_queryable(recordings, tmp_path, capsys):
    out = tmp_path / "expert.rrd"
    assert view_main([str(recordings / "expert"), "--save", str(out)]) == 0
    verify = subprocess.run([rerun_cli(), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    import rerun as rr

    from objnav_data.recording.reader import Recording

    rec = Recording(recordings / "expert")
    steps = sorted(rec.index.column("steps").to_pylist())
    with rr.server.Server(datasets={"episodes": [str(out)]}) as server:
        dataset = server.client().get_dataset("episodes")
        assert len(dataset.segment_ids()) == 2  # each episode its own recording
        names = {c.name for c in dataset.schema().component_columns()}
        for column in ("/world/map/floor:Boxes3D:centers", "/world/map/trajectory:LineStrips3D:strips",
                       "/world/map/visits:Boxes3D:centers", "/camera/rgb:Image:buffer",
                       "/plots/reward/total:Scalars:scalars", "/world/map/shortest_path:LineStrips3D:strips"):
            assert column in names, column
        table = dataset.reader(index="step").to_arrow_table()
    counts = {}
    for seg in set(table.column("rerun_segment_id").to_pylist()):
        part = table.filter(table.column("rerun_segment_id").to_numpy(zero_copy_only=False) == seg)
        counts[seg] = {name: part.num_rows - part.column(name).null_count
                       for name in ("/world/map/trajectory:LineStrips3D:strips", "/camera/rgb:Image:buffer",
                                    "/world/map/visits:Boxes3D:centers", "/plots/reward/total:Scalars:scalars")}
    got = sorted(c["/camera/rgb:Image:buffer"] for c in counts.values())
    assert got == [n + 1 for n in steps]  # one frame per observation
    for c in counts.values():
        frames = c["/camera/rgb:Image:buffer"]
        assert c["/world/map/trajectory:LineStrips3D:strips"] == frames == c["/world/map/visits:Boxes3D:centers"]
        assert c["/plots/reward/total:Scalars:scalars"] == frames - 1  # one reward per action


def test_compare_two_policies_on_one_dataset_episode(recordings, tmp_path, capsys):
    import rerun as rr

    expert, random = (sorted((recordings / p / "episodes").glob("*.mcap")) for p in ("expert", "random"))
    assert expert[0].name == random[0].name != random[1].name  # the same plan: the same dataset episodes
    out = tmp_path / "compare.rrd"
    assert view_main([str(expert[0]), str(random[0]), "--compare", "--save", str(out),
                      "--png", str(tmp_path / "compare.png")]) == 0
    verify = subprocess.run([rerun_cli(), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    with rr.server.Server(datasets={"cmp": [str(out)]}) as server:
        dataset = server.client().get_dataset("cmp")
        assert len(dataset.segment_ids()) == 1  # one recording holds both agents
        names = {c.name for c in dataset.schema().component_columns()}
        table = dataset.reader(index="step").to_arrow_table()
    for agent in ("expert", "random"):
        for column in (f"/world/map/agents/{agent}/trajectory:LineStrips3D:strips", f"/camera/{agent}/rgb:Image:buffer",
                       f"/plots/reward/{agent}:Scalars:scalars", f"/plots/return/{agent}:Scalars:scalars"):
            assert column in names, column
    from objnav_data.recording.reader import read_episode

    for agent, path in (("expert", expert[0]), ("random", random[0])):
        frames = table.num_rows - table.column(f"/camera/{agent}/rgb:Image:buffer").null_count
        assert frames == len(read_episode(path, frames=False).steps["step"])  # every step of each, on `step`
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    capsys.readouterr()
    assert view_main([str(expert[0]), str(random[1]), "--compare", "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert "--compare shows one dataset episode" in err and len(err.strip().splitlines()) == 1
    assert view_main([str(expert[0]), "--compare", "--save", str(tmp_path / "y.rrd")]) == 2


@pytest.fixture(scope="module")
def forty(tmp_path_factory) -> Path:
    rec = tmp_path_factory.mktemp("overview") / "forty"
    assert record_main(["--out", str(rec), "--episodes", "40", "--size", "32", "--num-scenes", "2", "--seed", "2",
                        "--max-steps", "60", "--policy", "expert"]) == 0
    return rec


def test_overview_of_a_40_episode_recording(forty, tmp_path, capsys):
    import rerun as rr

    from objnav_data.recording.reader import Recording
    from viewers.overview import binned, overview

    rec = forty
    o = overview(rec)
    index = Recording(rec).index.to_pylist()
    assert len(o.rows) == 40 and o.success.mean() == np.mean([r["success"] for r in index])
    assert sum(n for _, _, n in o.by_target.values()) == 40 == sum(n for _, _, n in o.by_difficulty.values())
    for target, (success, spl, n) in o.by_target.items():
        mine = [r for r in index if r["target"] == target]
        assert n == len(mine) and success == np.mean([r["success"] for r in mine])
    centres, means = binned(o, o.success)  # each bin's mean against the episodes that fall in it
    edges = o.bins
    for b, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        inside = [r["success"] for r in index if lo <= r["shortest_path_length"] < hi or
                  (b == len(edges) - 2 and r["shortest_path_length"] >= hi)]
        assert (np.isnan(means[b]) and not inside) or means[b] == pytest.approx(np.mean(inside))
    png, rrd = tmp_path / "overview.png", tmp_path / "overview.rrd"
    assert view_main([str(rec), "--overview", "--png", str(png), "--save", str(rrd)]) == 0
    assert png.stat().st_size > 30_000
    verify = subprocess.run([rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    with rr.server.Server(datasets={"ov": [str(rrd)]}) as server:
        dataset = server.client().get_dataset("ov")
        names = {c.name for c in dataset.schema().component_columns()}
        table = dataset.reader(index="episode").to_arrow_table()
    for column in ("/distance/success/episodes:Scalars:scalars", "/distance/spl/binned:Scalars:scalars",
                   "/bars/target_success:BarChart:values", "/bars/lengths:BarChart:values",
                   "/episodes/success:Scalars:scalars", "/episodes/episode:TextLog:text"):
        assert column in names, column
    assert table.num_rows - table.column("/episodes/success:Scalars:scalars").null_count == 40  # the table
    capsys.readouterr()
    assert view_main([str(rec), str(rec), "--overview", "--save", str(tmp_path / "x.rrd")]) == 2
    assert "--overview takes one recording directory" in capsys.readouterr().err


def test_png_expert_and_random_side_by_side(recordings, tmp_path):
    out = tmp_path / "fig.png"
    expert = sorted((recordings / "expert" / "episodes").glob("*.mcap"))[0]
    random = sorted((recordings / "random" / "episodes").glob("*.mcap"))[0]
    assert view_main([str(expert), str(random), "--png", str(out)]) == 0
    import matplotlib.image

    img = (matplotlib.image.imread(out)[..., :3] * 255).astype(int)
    assert img.shape[1] > 1.6 * img.shape[0]  # two panels side by side
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r > 220) & (g > 100) & (g < 160) & (b < 60)).sum() > 50  # the orange shortest path
    assert ((r < 60) & (g > 90) & (g < 140) & (b > 150)).sum() > 50  # the blue agent path


def test_truncated_episode_opens_and_says_so(tmp_path, capsys):
    env = make_env(split="val", procedural_scenes=1, episodes_per_scene=12, width=48, height=48)
    writer = RecordingWriter(tmp_path / "cut", RecorderOptions(flush_every=2))
    obs, info = env.reset(seed=0)
    ep = writer.begin(info["episode_start"], obs, info["record"], "expert")
    policy = ExpertPolicy()
    for _ in range(7):
        a = policy(env)
        obs, r, term, trunc, info = env.step(a)
        if ep.step(a, obs, info["record"], info.get("episode_end")):
            break
    ep.abort()  # what a killed recorder leaves
    part = next((tmp_path / "cut" / "episodes").glob(".*.part"))
    assert view_main([str(part), "--png", str(tmp_path / "cut.png"), "--save", str(tmp_path / "cut.rrd")]) == 0
    assert (tmp_path / "cut.png").stat().st_size > 10_000 and (tmp_path / "cut.rrd").stat().st_size > 10_000
    from viewers.episode_rerun import episode_text
    from objnav_data.recording.reader import read_episode

    assert "TRUNCATED" in episode_text(read_episode(part))


def test_not_a_recording_is_one_line_exit_2(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello")
    assert view_main([str(junk), "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err
    assert view_main([str(tmp_path / "missing.mcap"), "--png", str(tmp_path / "x.png")]) == 2


def _pixels(path: Path) -> np.ndarray:
    import matplotlib.image

    return (matplotlib.image.imread(path)[..., :3] * 255).astype(int)


def _near(img: np.ndarray, rgb: tuple, tol: int = 25) -> int:
    return int(np.all(np.abs(img - np.array(rgb)) < tol, axis=-1).sum())


def _region(img: np.ndarray, top: float, bottom: float, left: float, right: float) -> np.ndarray:
    h, w = img.shape[:2]
    return img[int(top * h):int(bottom * h), int(left * w):int(right * w)]


def _frames_drawn(img: np.ndarray) -> bool:
    """A first-person frame (top of the right column, left of where the viewer's notices pop up) is
    drawn, not a dark empty view."""
    return _region(img, 0.06, 0.45, 0.61, 0.82).std() > 20


def _check_screenshot(path: Path) -> None:
    img = _pixels(path)
    assert img.std() > 20, "blank screenshot"
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    grey = (abs(r - g) < 12) & (abs(g - b) < 12) & (r > 110) & (r < 235)
    assert grey.sum() > 5_000, "no floor grid in the screenshot"
    orange = (r > 180) & (g > 70) & (g < 170) & (b < 90)
    assert orange.sum() > 30, "no shortest path in the screenshot"


def _spawn_viewer(scratch: Path):
    """The native viewer, headless, with its scratch directory (rerun-data-*) under `scratch`: the
    binary makes one in TMPDIR as it starts and leaves it there."""
    import rerun as rr

    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    old = os.environ.get("TMPDIR")
    os.environ["TMPDIR"] = str(scratch)
    try:
        return rr.experimental.ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                                  executable_path=rerun_cli())
    finally:
        if old is None:
            del os.environ["TMPDIR"]
        else:
            os.environ["TMPDIR"] = old


def _loaded_screenshot(rrd: Path, out: Path, timeline: str, ready=lambda img: True):
    """Open `rrd` in the native viewer with nothing set, wait until it has loaded (no source loading,
    the cursor at the end of `timeline`, and `ready(pixels)` of a screenshot), save that screenshot;
    the viewer's state then."""
    needs(Path("/usr/share/vulkan/icd.d").is_dir() and any(Path("/usr/share/vulkan/icd.d").iterdir()),
           "a Vulkan driver (Debian mesa-vulkan-drivers)")
    viewer = _spawn_viewer(out.parent)
    try:
        viewer.open(str(rrd))
        deadline = time.time() + 60
        while True:
            state = viewer.get_state()
            rec = state.recordings[0] if state.recordings else None
            end = {t.name: t.end for t in rec.timelines}.get(timeline) if rec else None
            if rec is not None and not state.loading and end is not None and rec.current_time == end:
                viewer.save_screenshot(str(out))
                if ready(_pixels(out)) or time.time() > deadline:
                    return state
            elif time.time() > deadline:
                raise AssertionError(f"the viewer did not load {rrd} in 60 s: {state}")
            time.sleep(0.25)
    finally:
        viewer.quit()


def test_native_viewer_screenshot_at_a_step(recordings, tmp_path):
    needs(Path("/usr/share/vulkan/icd.d").is_dir() and any(Path("/usr/share/vulkan/icd.d").iterdir()),
           "a Vulkan driver (Debian mesa-vulkan-drivers)")
    rrd = tmp_path / "one.rrd"
    assert view_main([str(recordings / "expert"), "--limit", "1", "--save", str(rrd)]) == 0
    viewer = _spawn_viewer(tmp_path)
    try:
        viewer.open(str(rrd))
        viewer.set_time("step", sequence=5, play_state="paused")
        time.sleep(1.0)
        out = tmp_path / "native.png"
        viewer.save_screenshot(str(out))
        state = viewer.get_state()
    finally:
        viewer.quit()
    assert state.recordings[0].current_time == 5
    _check_screenshot(out)
    shutil.copy(out, Path(os.environ.get("OBJNAV_SCREENSHOTS", tmp_path)) / "native_viewer.png")


def test_viewer_opens_on_the_step_timeline_at_the_last_step(recordings, tmp_path):
    """Opened with nothing set, the viewer shows `step` (not wall time), at the episode's last step,
    with the map, the blue trajectory, the frame and the plots drawn."""
    from objnav_data.recording.reader import Recording, read_episode
    from viewers.episode_rerun import BLUE, blueprint

    rec = Recording(recordings / "expert")
    first = rec.directory / sorted(rec.index.column("file").to_pylist())[0]
    panel = blueprint(read_episode(first, frames=False)).time_panel
    assert (panel.timeline, panel.play_state) == ("step", "following")
    rrd = tmp_path / "one.rrd"
    assert view_main([str(first), "--save", str(rrd)]) == 0
    last = len(read_episode(first, frames=False).steps["step"]) - 1
    out = tmp_path / "opened.png"
    state = _loaded_screenshot(rrd, out, "step", ready=lambda img: _near(img, BLUE) > 100 and _frames_drawn(img))
    recording = state.recordings[0]
    assert recording.current_timeline == "step" and recording.current_time == last
    _check_screenshot(out)
    assert _near(_pixels(out), BLUE) > 100, "no blue trajectory in the screenshot"
    assert _frames_drawn(_pixels(out)), "no first-person frame in the screenshot"
    shutil.copy(out, Path(os.environ.get("OBJNAV_SCREENSHOTS", tmp_path)) / "native_viewer_opened.png")


def test_compare_and_overview_in_the_native_viewer(recordings, forty, tmp_path):
    """The comparison opens on `step` at its end with both agents' trajectories in their colours; the
    overview opens with its plots and table drawn."""
    from viewers.compare_rerun import AGENT_COLOURS

    expert, random = (sorted((recordings / p / "episodes").glob("*.mcap"))[0] for p in ("expert", "random"))
    rrd = tmp_path / "compare.rrd"
    assert view_main([str(expert), str(random), "--compare", "--save", str(rrd)]) == 0
    out = tmp_path / "compare.png"
    both = lambda img: (_near(img, AGENT_COLOURS[0]) > 100 and _near(img, AGENT_COLOURS[1]) > 30  # noqa: E731
                        and _frames_drawn(img)
                        and _near(_region(img, 0.6, 0.77, 0.0, 0.6), AGENT_COLOURS[0]) > 20)  # the reward plot
    state = _loaded_screenshot(rrd, out, "step", ready=both)
    assert state.recordings[0].current_timeline == "step"
    assert both(_pixels(out)), "the two agents' trajectories and their frames are not all drawn"
    assert {v.name for v in state.views} >= {"expert: first-person RGB", "random: first-person RGB", "return so far"}
    ov = tmp_path / "overview.rrd"
    assert view_main([str(forty), "--overview", "--save", str(ov)]) == 0
    shot = tmp_path / "overview.png"
    bars = lambda img: _region(img, 0.38, 0.62, 0.0, 0.75).std() > 20  # noqa: E731  (the bar charts drawn)
    state = _loaded_screenshot(ov, shot, "start_distance_mm", ready=bars)
    assert state.recordings[0].current_timeline == "start_distance_mm"
    assert {v.view_class for v in state.views} >= {"TimeSeries", "BarChart", "Dataframe"}
    assert bars(_pixels(shot)), "the overview's bar charts are not drawn"
    for name, path in (("native_viewer_compare.png", out), ("native_viewer_overview.png", shot)):
        shutil.copy(path, Path(os.environ.get("OBJNAV_SCREENSHOTS", tmp_path)) / name)


def test_web_viewer_screenshot_in_chromium(recordings, tmp_path):
    needs(shutil.which("chromium") is not None, "Debian chromium")
    needs(node_package("playwright-core"), "playwright-core (npm install in tests/web)")
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "viewers.cli", str(recordings / "expert"), "--limit", "1",
                             "--serve-web", "--web-port", str(web), "--grpc-port", str(grpc)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        deadline = time.time() + 60
        while "serving" not in line and time.time() < deadline:
            line = proc.stdout.readline()
        url = line.split()[3]
        assert url.startswith(f"http://127.0.0.1:{web}/?url=")
        out = tmp_path / "web.png"
        shot = subprocess.run(["node", str(WEB / "screenshot.mjs"), url, str(out), "8000"], capture_output=True,
                              text=True, timeout=120)
        assert shot.returncode == 0, shot.stderr
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    _check_screenshot(out)


def test_serve_web_serves_every_episode_and_refuses_a_taken_port(recordings):
    """Without a browser: a recording of several episodes is served (the data server outlived only
    its first episode's stream, and the second episode's send failed with a traceback), and a
    second viewer on the same ports stops at once with one line."""
    web, grpc = _free_port(), _free_port()
    cmd = [sys.executable, "-m", "viewers.cli", str(recordings / "expert"), "--serve-web", "--web-port", str(web),
           "--grpc-port", str(grpc)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # printed once every episode was sent
        assert line.startswith("serving 2 episodes: "), (line, proc.stderr.read() if proc.poll() is not None else "")
        assert proc.poll() is None
        with socket.create_connection(("127.0.0.1", grpc), timeout=5):
            pass
        second = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert second.returncode == 2 and second.stderr.count("\n") == 1
        assert f"--web-port {web}: cannot serve on it" in second.stderr
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_demo_recordings_are_made_again_on_a_second_run(tmp_path, capsys):
    """`make demo` run twice: its own recordings from the first run are replaced, not refused."""
    from objnav_data.recording import Recording
    from viewers.demo import record_and_view

    for policy in ("expert", "random"):  # what an earlier demo left (smaller, to keep this test short)
        assert record_main(["--out", str(tmp_path / f"recording-{policy}"), "--episodes", "1", "--size", "16",
                            "--policy", policy]) == 0
    written = record_and_view(tmp_path)
    assert "replacing the earlier demo's" in capsys.readouterr().out
    assert Recording(tmp_path / "recording-expert").index.num_rows == 4  # the demo's own 4 episodes, 224x224
    assert (tmp_path / "trajectories_expert_vs_random.png") in written


def test_demo_refuses_bad_input_in_one_line_before_any_work(tmp_path, capsys):
    """`make demo OUT=...` naming a file, or a mistyped flag: one line, exit 2, nothing written."""
    from viewers.demo import main as demo_main

    a_file = tmp_path / "a-file"
    a_file.write_text("mine")
    assert demo_main(["--out", str(a_file)]) == 2
    assert demo_main(["--outt", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"objnav-demo: error: --out {a_file}: exists and is not a directory; choose another path",
                   "objnav-demo: error: unrecognized arguments: --outt " + str(tmp_path / "x")
                   + " (see objnav-demo --help)"]
    assert a_file.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]
