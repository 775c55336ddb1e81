"""Tools from outside Python that some tests drive (Rerun's viewers, chromium, Node clients):
skipped where missing, but failed in CI, where `make test` installs them
(tests/install_system_deps.sh)."""

import os
import shutil
from pathlib import Path

import pytest

WEB = Path(__file__).parent / "web"  # the Node clients' package (npm install there)


def needs(condition: bool, what: str) -> None:
    """Skip where a system tool is missing, but fail in CI, where `make test` installs it."""
    if not condition:
        if os.environ.get("CI"):
            pytest.fail(f"{what} is missing in CI; `make test` should have installed it")
        pytest.skip(f"{what} is not installed (make test installs it when run as root)")


def node_package(name: str) -> bool:
    """Node and the npm package `name` are there (tests/web/node_modules)."""
    return shutil.which("node") is not None and (WEB / "node_modules" / name).is_dir()
