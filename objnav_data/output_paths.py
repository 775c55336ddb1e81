"""Output paths checked before any work starts: a bad `--out` is one line at once, not a traceback
after minutes of work, and nothing is left behind."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from objnav_data.errors import ObjnavError


def _writable_parent(path: Path, flag: str) -> None:
    """The nearest existing ancestor is a directory this process can write in."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ObjnavError(f"{flag} {path}: {parent} is a file, not a directory; choose another path")
    try:  # a probe: permissions, read-only mounts and pseudo file systems all answer the same way
        fd, probe = tempfile.mkstemp(prefix=".objnav-probe-", dir=parent)
    except OSError as exc:
        raise ObjnavError(f"{flag} {path}: cannot write in {parent} ({exc.strerror}); choose another path") from None
    os.close(fd)
    os.unlink(probe)


def output_file(path: str | Path, suffixes: tuple[str, ...], flag: str) -> Path:
    """A file to write: not a directory, one of `suffixes`, in a directory that can be written."""
    path = Path(path)
    if path.is_dir():
        raise ObjnavError(f"{flag} {path}: is a directory; give a file name ending in {' or '.join(suffixes)}")
    if path.suffix.lower() not in suffixes:
        raise ObjnavError(f"{flag} {path}: must end in {' or '.join(suffixes)}")
    _writable_parent(path, flag)
    return path


def output_dir(path: str | Path, flag: str) -> Path:
    """A directory to write into (created later, by the work): not an existing file, and creatable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ObjnavError(f"{flag} {path}: exists and is not a directory; choose another path")
    if not path.exists():
        _writable_parent(path, flag)
    elif not os.access(path, os.W_OK | os.X_OK):
        raise ObjnavError(f"{flag} {path}: cannot write in it (permission denied); choose another path")
    return path


def outside_recording(path: str | Path, recording: str | Path, flag: str) -> None:
    """`path` is none of the recording's own files (its index, its recording.json, its episodes/):
    an output written there would replace what it was made from."""
    path, recording = Path(path).resolve(), Path(recording).resolve()
    own = (recording / "index.parquet", recording / "recording.json", recording)
    if path in own or path.is_relative_to(recording / "episodes"):
        raise ObjnavError(f"{flag} {path}: is part of the recording {recording} it is made from; "
                          "write it outside the recording")
