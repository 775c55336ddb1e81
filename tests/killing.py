"""Run a command and SIGKILL it the moment a condition holds (crash-safety tests)."""

import os
import signal
import subprocess
import time
from typing import Callable


def kill_when(cmd: list[str], ready: Callable[[], bool], timeout: float, poll: float = 0.05) -> None:
    """Start `cmd`, poll `ready()` until it is true (or `timeout` s pass), then SIGKILL the process."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + timeout
        while time.time() < deadline and not ready():
            time.sleep(poll)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
