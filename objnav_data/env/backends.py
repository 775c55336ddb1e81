"""The controllers an env can run on: the embedded simulator or AI2-THOR (`make_controller`).

The real AI2-THOR backend is `ai2thor.controller.Controller` built from the challenge config.

It needs the optional extra (`pip install 'objnav[thor]'`), the Unity build of the challenge's
commit (downloaded by ai2thor on first use) and a display or CloudRendering (Vulkan). Where any
of that is missing it fails at once with one line that names `--sim embedded`.
The wrapper adds the two queries the environment needs on every backend, `geodesic_distance`
and `shortest_path`, from AI2-THOR's own shortest-path helpers (`ai2thor.util.metrics`).
"""

from __future__ import annotations

import math
import os

from objnav_data.errors import ObjnavError

THOR_BUILD_ID = "bad5bc2b250615cb766ffb45d455c211329af17e"  # challenge_config.yaml: thor_build_id


def make_controller(sim: str, scene: str | None = None, **config):
    """The embedded simulator or AI2-THOR, from the same challenge-style config."""
    match sim:
        case "embedded":
            from objnav_data.sim import EmbeddedController

            dataset_dir = config.pop("dataset_dir", None)
            return EmbeddedController(scene, dataset_dir=dataset_dir, **config)
        case "thor":
            config.pop("dataset_dir", None)
            config.pop("seed", None)
            return make_thor_controller(scene, **config)
    raise ObjnavError(f"unknown sim {sim!r}: use 'embedded' or 'thor'")


class ThorUnavailable(ObjnavError):
    """AI2-THOR cannot run here."""


class ThorController:
    """`ai2thor.controller.Controller` plus the env's geodesic and path queries."""

    def __init__(self, controller) -> None:
        from ai2thor.util import metrics

        self._c = controller
        self._metrics = metrics

    def step(self, action=None, **params):
        return self._c.step(action, **params) if action is not None else self._c.step(**params)

    def reset(self, scene=None):
        return self._c.reset(scene=scene) if scene else self._c.reset()

    def stop(self) -> None:
        self._c.stop()

    @property
    def last_event(self):
        return self._c.last_event

    def _position(self, x, z) -> dict:
        agent = self._c.last_event.metadata["agent"]["position"]
        return {"x": agent["x"] if x is None else x, "y": agent["y"], "z": agent["z"] if z is None else z}

    def shortest_path(self, object_type: str, x: float | None = None, z: float | None = None):
        try:
            corners = self._metrics.get_shortest_path_to_object_type(self._c, object_type, self._position(x, z))
        except ValueError:
            return None
        return [(c["x"], c["z"]) for c in corners]

    def geodesic_distance(self, object_type: str, x: float | None = None, z: float | None = None) -> float:
        try:
            corners = self._metrics.get_shortest_path_to_object_type(self._c, object_type, self._position(x, z))
        except ValueError:
            return math.inf
        return float(self._metrics.path_distance(corners))


def make_thor_controller(scene: str | None = None, *, width: int = 640, height: int = 480,
                         renderDepthImage: bool = False, build: str = THOR_BUILD_ID, **initialize) -> ThorController:
    """Start AI2-THOR with the challenge's `initialize` keys; ThorUnavailable where it cannot run."""
    try:
        from ai2thor.controller import Controller
    except ImportError:
        raise ThorUnavailable(
            "the AI2-THOR backend needs the 'thor' extra: pip install 'objnav[thor]'; or use --sim embedded"
        ) from None
    kwargs = dict(commit_id=build, width=width, height=height, renderDepthImage=renderDepthImage, **initialize)
    if scene:
        kwargs["scene"] = scene
    if not os.environ.get("DISPLAY"):
        from ai2thor.platform import CloudRendering

        kwargs["platform"] = CloudRendering
    try:
        return ThorController(Controller(**kwargs))
    except Exception as exc:  # ai2thor raises many types while downloading or launching Unity
        raise ThorUnavailable(
            f"AI2-THOR could not start build {build} ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
            "it needs the Unity build (downloaded on first use, so a network) and a display or Vulkan for "
            "CloudRendering; use --sim embedded"
        ) from None
