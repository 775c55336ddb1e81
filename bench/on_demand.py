"""Yardstick packages a bench installs into the venv on demand (pip), for the bench only."""

from __future__ import annotations

import importlib.util
import subprocess
import sys


def have(module: str, package: str) -> bool:
    """True when `module` imports, after installing `package` if it was missing."""
    if importlib.util.find_spec(module) is None:
        print(f"installing {package} for the yardstick (this bench only) ...", flush=True)
        if subprocess.run([sys.executable, "-m", "pip", "install", "-q", package]).returncode:
            print(f"  could not install {package}; yardstick skipped")
            return False
        importlib.invalidate_caches()
    return True
