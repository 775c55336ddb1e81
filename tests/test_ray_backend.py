"""`--backend ray` on a real two-node Ray cluster on this machine (`ray start --head` and a second
node joined to it, each its own raylet with its own resources): recording and training spread
over both nodes give the same episodes and weights as the local backend, and a node killed
mid-recording leaves every episode present exactly once."""

from __future__ import annotations

import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from behaviour_digest import recording_digest
from objnav_data.cli.record import main as record_main
from objnav_train.cli import main as train_main

RAY = Path(sys.executable).with_name("ray")
RECORD = ["--size", "32", "--num-scenes", "2", "--split", "val", "--seed", "3", "--max-steps", "40",
          "--policy", "random", "--workers", "2"]
TRAIN = ["--workers", "2", "--rollout", "16", "--size", "32", "--checkpoint-every", "1", "--val-episodes", "2",
         "--num-minibatches", "2", "--seed", "7", "--set", "env.procedural_scenes=1", "--set",
         "env.episodes_per_scene=12", "--set", "env.max_steps=40", "--steps", "64", "--set", "threads=1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray(*args: str) -> str:
    done = subprocess.run([str(RAY), *args], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout[-1500:] + done.stderr[-1500:]
    return done.stdout + done.stderr


@pytest.fixture(scope="module")
def cluster():
    """Head (2 CPUs) and a second node (2 CPUs) joined to it; both stopped afterwards."""
    pytest.importorskip("ray", reason="the ray extra: pip install '.[ray]' (make test installs it)")
    # Ray 2.61 starts every cluster with token authentication: the nodes, and the drivers this
    # process and its children start, share one token (older Rays ignore it)
    token_before = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    port = _free_port()
    common = ["--num-cpus", "2", "--object-store-memory", str(200 * 2**20), "--disable-usage-stats"]
    _ray("start", "--head", "--port", str(port), "--include-dashboard", "false", "--resources",
         '{"head_node": 1}', *common)
    address = f"127.0.0.1:{port}"
    try:
        _ray("start", "--address", address, "--resources", '{"second_node": 1}', *common)
        yield address
    finally:
        subprocess.run([str(RAY), "stop", "--force"], capture_output=True, timeout=120)
        if token_before is None:
            os.environ.pop("RAY_AUTH_TOKEN", None)
        else:
            os.environ["RAY_AUTH_TOKEN"] = token_before


def _node_with(address: str, resource: str) -> str:
    """The id of the live node that has `resource`, from the cluster itself (marked in the output:
    Ray prints its own warnings there too, such as lagging heartbeats on a busy machine)."""
    code = ("import ray; ray.init(address=%r, log_to_driver=False); "
            "print(*('node-id=' + n['NodeID'] for n in ray.nodes() if n['Alive'] and %r in n['Resources']))"
            % (address, resource))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    ids = [w.removeprefix("node-id=") for w in out.stdout.split() if w.startswith("node-id=")]
    assert len(ids) == 1, f"live nodes with {resource}: {ids}\n{out.stdout[-1500:]}{out.stderr[-1500:]}"
    return ids[0]


def _join_node(address: str, resource: str) -> str:
    """A further node (2 CPUs) joined to the cluster, to be killed; its id."""
    _ray("start", "--address", address, "--resources", '{"%s": 1}' % resource, "--num-cpus", "2",
         "--object-store-memory", str(200 * 2**20), "--disable-usage-stats")
    return _node_with(address, resource)


def _node_processes(node_id: str) -> list[int]:
    """The node's raylet and every process under it (its workers, the actors): a machine going down."""
    raylet = _raylet_of(node_id)
    parent = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text()
        except OSError:
            continue
        parent[int(proc.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, grew = {raylet}, True
    while grew:
        grew = False
        for pid, ppid in parent.items():
            if ppid in tree and pid not in tree:
                tree.add(pid)
                grew = True
    return sorted(tree)


def _raylet_of(node_id: str) -> int:
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            args = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if args and args[0].endswith(b"raylet") and f"--node_id={node_id}".encode() in args:
            return int(proc.name)
    raise AssertionError(f"no raylet for node {node_id}")


def _cli(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "RAY_DEDUP_LOGS": "0"})


def test_recording_spreads_over_both_nodes_and_equals_local(cluster, tmp_path):
    assert record_main(["--out", str(tmp_path / "local"), "--episodes", "6", *RECORD]) == 0
    done = _cli(["objnav_data.cli.record", "--out", str(tmp_path / "ray"), "--episodes", "6", *RECORD,
                 "--backend", "ray", "--ray-address", cluster])
    assert done.returncode == 0, done.stderr[-2000:]
    nodes = re.findall(r"node (\w+): (\d+) episodes", done.stdout)
    assert len(nodes) == 2 and sum(int(n) for _, n in nodes) == 6  # both nodes recorded
    assert recording_digest(tmp_path / "ray") == recording_digest(tmp_path / "local")


def test_training_on_both_nodes_gives_the_local_weights(cluster, tmp_path):
    assert train_main([*TRAIN, "--out", str(tmp_path / "local")]) == 0
    done = _cli(["objnav_train.cli", *TRAIN, "--out", str(tmp_path / "ray"), "--backend", "ray",
                 "--ray-address", cluster])
    assert done.returncode == 0, done.stderr[-2000:]
    assert re.search(r"2 env workers on 2 node\(s\)", done.stdout + done.stderr)
    assert len(re.findall(r"\w{12} [\d,]+ \(1 worker\(s\)\)", done.stdout + done.stderr)) == 2  # per-node throughput
    a = torch.load(tmp_path / "local" / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    b = torch.load(tmp_path / "ray" / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_node_killed_mid_recording_keeps_every_episode_once(cluster, tmp_path):
    """SIGKILL of the second node (its raylet and its workers) while it records: its episodes in flight are re-run on
    the head from their seeds; the recording ends with every requested episode exactly once, and
    its files equal a local recording of the same seed."""
    n = 40
    out = tmp_path / "ray"
    node = _node_with(cluster, "second_node")
    slow = [*RECORD, "--policy", "expert", "--size", "128", "--max-steps", "100"]  # long enough to be cut
    proc = subprocess.Popen([sys.executable, "-m", "objnav_data.cli.record", "--out", str(out), "--episodes", str(n),
                             *slow, "--backend", "ray", "--ray-address", cluster],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "episodes").glob("*.mcap"))) < 2:
        time.sleep(0.02)
    assert proc.poll() is None, "still recording when the node is killed"
    for pid in _node_processes(node):  # SIGKILL the whole second node: raylet, workers, actors
        os.kill(pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-2000:]
    assert "record worker was lost" in stderr, stderr[-1500:]  # said in the log
    survivors = re.findall(r"node (\w+): (\d+) episodes", stdout)
    assert sum(int(k) for _, k in survivors) == n  # counted once, whichever node finished it
    import pyarrow.parquet as pq

    index = pq.read_table(out / "index.parquet").to_pylist()
    assert len(index) == n and len({r["record_id"] for r in index}) == n
    assert sorted(p.name for p in (out / "episodes").iterdir()) == sorted(Path(r["file"]).name for r in index)
    assert record_main(["--out", str(tmp_path / "local"), "--episodes", str(n), *slow]) == 0
    assert recording_digest(out) == recording_digest(tmp_path / "local")


def test_node_killed_mid_training_recollects_and_ends_with_the_local_weights(cluster, tmp_path):
    """The second node dies while training: its env worker is replaced, the cut rollout collected
    again from its start (envs, sampling generator restored), and the run ends bit for bit where
    the local backend's does."""
    node = _join_node(cluster, "third_node")  # the second one died in the recording test
    args = [*TRAIN, "--steps", "800"]
    proc = subprocess.Popen([sys.executable, "-m", "objnav_train.cli", *args, "--out", str(tmp_path / "ray"),
                             "--backend", "ray", "--ray-address", cluster],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and not (tmp_path / "ray" / "checkpoints" / "latest.pt").exists():
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "still training when the node is killed: " + proc.communicate()[0][-2000:]
    for pid in _node_processes(node):
        os.kill(pid, signal.SIGKILL)
    output, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, output[-2000:]
    assert "collecting this rollout again" in output, output[-2000:]
    assert train_main([*args, "--out", str(tmp_path / "local")]) == 0
    a = torch.load(tmp_path / "local" / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    b = torch.load(tmp_path / "ray" / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_driver_killed_leaves_a_recording_repair_completes(cluster, tmp_path):
    out = tmp_path / "ray"
    slow = [*RECORD, "--policy", "expert", "--size", "128", "--max-steps", "100"]
    proc = subprocess.Popen([sys.executable, "-m", "objnav_data.cli.record", "--out", str(out), "--episodes", "40",
                             *slow, "--backend", "ray", "--ray-address", cluster],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "episodes").glob("*.mcap"))) < 3:
        time.sleep(0.02)
    proc.kill()  # SIGKILL: no index written; Ray ends the driver's actors with it
    proc.wait(timeout=60)
    time.sleep(3)  # the actors' owner is gone: Ray ends them (an episode they were writing stays a .part)
    from objnav_data.cli.main import main as data_main

    assert data_main(["repair", str(out)]) == 0
    assert data_main(["verify", str(out)]) == 0
    import pyarrow.parquet as pq

    index = pq.read_table(out / "index.parquet").to_pylist()
    assert 3 <= len(index) < 40 and len({r["record_id"] for r in index}) == len(index)


def test_ctrl_c_on_ray_ends_the_episodes_in_flight_and_indexes_them(cluster, tmp_path):
    """SIGINT to the driver (its process group, as a terminal's Ctrl-C): no more episodes are
    handed out, those in flight end on their actors, and the index names every file: exit 130,
    no file cut, `verify` exits 0."""
    import pyarrow.parquet as pq

    from objnav_data.cli.main import main as data_main

    out = tmp_path / "ray"
    slow = [*RECORD, "--policy", "expert", "--size", "128", "--max-steps", "100"]
    proc = subprocess.Popen([sys.executable, "-m", "objnav_data.cli.record", "--out", str(out), "--episodes", "40",
                             *slow, "--backend", "ray", "--ray-address", cluster],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "episodes").glob("*.mcap"))) < 3:
        time.sleep(0.02)
    assert proc.poll() is None, "still recording when interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "Traceback" not in err, err[-2000:]
    said = re.search(r"the (\d+) finished episodes are kept and indexed", err)
    assert said, err[-2000:]
    files = sorted(p.name for p in (out / "episodes").iterdir())
    index = pq.read_table(out / "index.parquet").to_pylist()
    assert 3 <= len(index) == int(said.group(1)) < 40
    assert files == sorted(Path(r["file"]).name for r in index)  # no .part: every episode in flight ended
    assert data_main(["verify", str(out)]) == 0


def test_driver_killed_mid_training_resumes_to_the_local_weights(cluster, tmp_path):
    """SIGKILL of a training driver on Ray, then `--resume` on Ray: the run ends bit for bit where an
    uninterrupted local run does."""
    args = [*TRAIN, "--steps", "640"]
    run = tmp_path / "ray"
    proc = subprocess.Popen([sys.executable, "-m", "objnav_train.cli", *args, "--out", str(run), "--backend", "ray",
                             "--ray-address", cluster], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not (run / "checkpoints" / "latest.pt").exists() and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the driver ended before it could be killed"
    proc.kill()
    proc.wait(timeout=60)
    done = _cli(["objnav_train.cli", "--resume", str(run), "--backend", "ray", "--ray-address", cluster])
    assert done.returncode == 0, done.stderr[-2000:]
    assert train_main([*args, "--out", str(tmp_path / "local")]) == 0
    a = torch.load(tmp_path / "local" / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    b = torch.load(run / "checkpoints" / "latest.pt", weights_only=False)["agent"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_driver_without_the_clusters_token_is_one_line(cluster, tmp_path):
    """Ray 2.61 clusters ask every driver for their token: one line naming where it goes, exit 2."""
    import ray

    if tuple(int(x) for x in ray.__version__.split(".")[:2]) < (2, 61):
        pytest.skip(f"Ray {ray.__version__} starts clusters without token authentication")
    env = {k: v for k, v in os.environ.items() if k != "RAY_AUTH_TOKEN"}
    env["HOME"] = str(tmp_path)  # no ~/.ray/auth_token
    done = subprocess.run([sys.executable, "-m", "objnav_data.cli.record", "--out", str(tmp_path / "rec"),
                           "--episodes", "1", "--size", "16", "--backend", "ray", "--ray-address", cluster],
                          capture_output=True, text=True, env=env, timeout=120)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr[-2000:]
    assert "asks for its authentication token" in lines[0] and "no Ray cluster there" not in lines[0], lines[0]

