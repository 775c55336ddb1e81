"""Fetch against a loopback HTTP server serving the real files; never the network."""

import functools
import http.server
import re
import socket
import threading

import pytest

from objnav_data.cli.main import main
from objnav_data.dataset.fetch import fetch, manifest, sha256_of, verify


class RangeHandler(http.server.SimpleHTTPRequestHandler):
    """Static files with `Range: bytes=N-` support, counting requests per path."""

    requests: list = []

    def log_message(self, *args):
        pass

    def do_GET(self):
        type(self).requests.append((self.path, self.headers.get("Range")))
        path = self.translate_path(self.path)
        try:
            data = open(path, "rb").read()
        except OSError:
            self.send_error(404)
            return
        m = re.match(r"bytes=(\d+)-", self.headers.get("Range") or "")
        start = int(m.group(1)) if m else 0
        self.send_response(206 if m else 200)
        self.send_header("Content-Length", str(len(data) - start))
        self.end_headers()
        self.wfile.write(data[start:])


@pytest.fixture()
def server(robothor_dir):
    RangeHandler.requests = []
    handler = functools.partial(RangeHandler, directory=str(robothor_dir))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()


def test_shipped_checksums_match_real_files(robothor_dir):
    entries = manifest("robothor-2021")
    assert len(entries) == 86  # 60 train + 15 val + 10 test + 1 debug scene files
    on_disk = sorted(str(p.relative_to(robothor_dir)) for p in robothor_dir.glob("*/episodes/*.json.gz"))
    assert sorted(e.path for e in entries) == on_disk
    assert verify("robothor-2021", robothor_dir) == []


def test_fetch_verifies_and_resumes(server, robothor_dir, tmp_path):
    dest = tmp_path / "ds"
    assert fetch("robothor-2021", dest, base_url=server, log=lambda *_: None) == 86
    assert verify("robothor-2021", dest) == []
    assert not list(dest.rglob("*.part"))

    # an interrupted download: half a .part on disk, the real file absent
    name = "val/episodes/FloorPlan_Val2_3.json.gz"
    full = (robothor_dir / name).read_bytes()
    (dest / name).unlink()
    (dest / (name + ".part")).write_bytes(full[: len(full) // 2])
    # a corrupted file is downloaded again
    bad = "train/episodes/FloorPlan_Train3_1.json.gz"
    (dest / bad).write_bytes(b"garbage")
    RangeHandler.requests = []
    assert fetch("robothor-2021", dest, base_url=server, log=lambda *_: None) == 2
    assert (f"/{name}", f"bytes={len(full) // 2}-") in RangeHandler.requests
    assert (f"/{bad}", None) in RangeHandler.requests
    assert len(RangeHandler.requests) == 2  # verified files are not downloaded again
    assert verify("robothor-2021", dest) == [] and sha256_of(dest / name) == sha256_of(robothor_dir / name)


def test_wrong_content_is_not_saved(server, tmp_path, robothor_dir):
    other = tmp_path / "mirror"
    for p in robothor_dir.glob("*/episodes/*.json.gz"):
        target = other / p.relative_to(robothor_dir)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(b"not the real file")
    handler = functools.partial(RangeHandler, directory=str(other))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        code = main(["fetch", "robothor-2021", "--dest", str(tmp_path / "d"),
                     "--base-url", f"http://127.0.0.1:{httpd.server_address[1]}"])
    finally:
        httpd.shutdown()
    assert code == 2
    assert not [p for p in (tmp_path / "d").rglob("*.json.gz")]


def test_no_network_fails_at_once_with_instructions(tmp_path, capsys):
    with socket.socket() as s:  # a port with nobody listening: refused at once
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["fetch", "robothor-2021", "--dest", str(tmp_path / "d"), "--base-url", f"http://127.0.0.1:{port}"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "by hand" in err and "f3c4f35bc397aff4d5236e269efe3ff41f6d218e" in err
    assert not (tmp_path / "d").exists()  # nothing downloaded: no empty folders left behind
