"""One writer per recording: an exclusive `flock` on `DIR/.writer.lock`, held while recording.

The kernel drops the lock when its process dies (SIGKILL included), so a killed recorder never
leaves a recording locked; a second writer fails at once with one line naming the first.
"""

from __future__ import annotations

import fcntl
import os
import socket
from pathlib import Path

from objnav_data.errors import ObjnavError

LOCK_NAME = ".writer.lock"


class WriterLock:
    """Held from construction until `release()`."""

    def __init__(self, directory: str | Path, what: str,
                 fix: str = "wait for it to finish or record into another directory") -> None:
        self.path = Path(directory) / LOCK_NAME
        self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(self._fd)
            os.close(self._fd)
            self._fd = None
            raise ObjnavError(f"{Path(directory)}: {holder} is writing this recording; {fix}") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{what} (pid {os.getpid()} on {socket.gethostname()})".encode(), 0)

    def fileno(self) -> int | None:
        """The lock's descriptor: a child process handed it holds the lock until it exits too."""
        return self._fd

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "WriterLock":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def writer_of(directory: str | Path) -> str | None:
    """Who holds the recording's writer lock now (None: nobody), without taking it for long."""
    path = Path(directory) / LOCK_NAME
    if not path.exists():
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _holder(fd)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _holder(fd: int) -> str:
    """What the lock's holder wrote into it ("a recorder (pid 12 on host)")."""
    return os.pread(fd, 300, 0).decode(errors="replace").strip() or "another process"
