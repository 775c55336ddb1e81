"""Unmodified AI2-THOR programs run offline: `ai2thor.controller.Controller` becomes the embedded
controller, with RoboTHOR's FloorPlan_* scenes approximated from a dataset directory.

Two ways in: `offline_ai2thor(dataset_dir)`, a context manager for library use, and `objnav-thor run
SCRIPT ARGS` (`objnav_data.cli.thor`), which starts the program with it on. Both also reach the
worker processes the program starts (the challenge evaluator's `multiprocessing`): a forked worker
inherits the patched module; a spawned one (or any Python the program starts) loads the
`sitecustomize.py` of `offline_site/`, put first on PYTHONPATH with the dataset directory in
OBJNAV_THOR_DATASET, which installs the same patch at start-up. Everything else of the `ai2thor`
package (e.g. `ai2thor.util.metrics`, the challenge's SPL) stays the real one, so the `thor` extra
must be installed. No Unity build, no server, no display is started.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from objnav_data.errors import ObjnavError
from objnav_data.sim.controller import EmbeddedController

DATASET_ENV = "OBJNAV_THOR_DATASET"
SITE_DIR = Path(__file__).with_name("offline_site")


def offline_controller_class(dataset_dir: str | Path | None) -> type:
    """`ai2thor.controller.Controller`'s stand-in: keyword arguments as AI2-THOR takes them
    (`scene=` among them), the RoboTHOR scenes rebuilt from `dataset_dir`."""
    root = None if dataset_dir is None else str(dataset_dir)

    class OfflineController(EmbeddedController):
        __doc__ = EmbeddedController.__doc__

        def __init__(self, **kwargs: object) -> None:
            scene = kwargs.pop("scene", None)
            super().__init__(scene, dataset_dir=root, **kwargs)

    OfflineController.__module__ = "ai2thor.controller"
    OfflineController.__qualname__ = OfflineController.__name__ = "Controller"
    return OfflineController


def ai2thor_controller_module():
    """The real `ai2thor.controller` module, or one line saying how to install it."""
    try:
        import ai2thor.controller
    except ImportError:
        raise ObjnavError("running an AI2-THOR program offline needs the ai2thor package (its metrics and "
                          "helpers stay real): pip install 'objnav[thor]'") from None
    return ai2thor.controller


def install(dataset_dir: str | Path | None) -> None:
    """Patch `ai2thor.controller.Controller` in this process (what the start-up hook calls)."""
    ai2thor_controller_module().Controller = offline_controller_class(dataset_dir)


def install_from_environment() -> None:
    """The start-up hook: patch when OBJNAV_THOR_DATASET is set (to a directory, or empty for none)."""
    if DATASET_ENV in os.environ:
        install(os.environ[DATASET_ENV] or None)


def dataset_root(dataset_dir: str | Path | None) -> Path | None:
    """The RoboTHOR episodes the FloorPlan_* scenes are rebuilt from: `dataset_dir`, or the default
    copy (None when there is none: procedural scenes only); one line when it holds no episodes."""
    from objnav_data.dataset.episodes import default_dataset_dir

    root = Path(dataset_dir) if dataset_dir is not None else default_dataset_dir()
    if root is not None and not any(root.glob("*/episodes")):
        raise ObjnavError(f"--dataset-dir {root}: no SPLIT/episodes folders there; fetch the episodes with "
                          "`objnav-data fetch robothor-2021 --dest DIR`")
    return root


def child_environment(dataset_dir: Path | None) -> dict:
    """The environment of a Python started offline: the start-up hook first on PYTHONPATH, the
    dataset directory, and DISPLAY set when absent (AI2-THOR programs start an X server without one;
    nothing is drawn offline)."""
    env = dict(os.environ)
    env[DATASET_ENV] = "" if dataset_dir is None else str(Path(dataset_dir).resolve())
    rest = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != str(SITE_DIR)]
    env["PYTHONPATH"] = os.pathsep.join([str(SITE_DIR), *rest])
    env.setdefault("DISPLAY", ":0")
    return env


@contextmanager
def offline_ai2thor(dataset_dir: str | Path | None = None):
    """Within the block, `ai2thor.controller.Controller(...)` is an `EmbeddedController` here and in
    the Pythons started from here (spawned workers); both restored on exit."""
    root = dataset_root(dataset_dir)
    module = ai2thor_controller_module()
    saved_class = module.Controller
    saved_env = {k: os.environ.get(k) for k in (DATASET_ENV, "PYTHONPATH", "DISPLAY")}
    module.Controller = offline_controller_class(root)
    os.environ.update(child_environment(root))
    try:
        yield module.Controller
    finally:
        module.Controller = saved_class
        for key, value in saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
