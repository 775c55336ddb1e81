"""`EmbeddedController`: the subset of AI2-THOR's `Controller` API that ObjectNav uses.

Same constructor keys as the challenge's `initialize` block, same action names and parameters,
same `Event.metadata` keys (`agent.position`, `agent.rotation`, `agent.cameraHorizon`,
`objects[*].objectId|objectType|position|visible|distance`, `lastActionSuccess`,
`errorMessage`, `errorCode`, `actionReturn`, `sceneName`), so the environment drives this simulator
and `ai2thor.controller.Controller` through one code path. As AI2-THOR's `step`: a failed action
(a blocked move, an unreachable teleport) sets `lastActionSuccess=False` and an `errorMessage`;
an invalid action, a missing or an invalid argument also sets `errorCode` (`InvalidAction`,
`MissingArguments`, `InvalidArgument`) and raises `ValueError`; `raise_for_failure=True` raises
`RuntimeError` for any other failure. Bad constructor values and unknown scenes raise
`SimulatorError` (one line).
"""

from __future__ import annotations

import math
from functools import partial
from dataclasses import dataclass, fields, replace
from pathlib import Path
from types import MappingProxyType

import numba
import numpy as np

from objnav_data.errors import ObjnavError
from objnav_data.sim import planner
from objnav_data.sim.expert import ExpertMemory, expert_action
from objnav_data.sim.navigation import Navigation, build_navigation
from objnav_data.sim.render import FRAME_CACHE_BYTES, Renderer, horizontal_fov
from objnav_data.sim.scene import AGENT_HEIGHT, Scene
from objnav_data.sim.visibility import SceneVisibility, scene_visibility

DEFAULT_SCENE = "Procedural_Train1"
HORIZON_MIN, HORIZON_MAX = -30.0, 60.0
GOAL_MARGIN = 0.15  # goal cells see the target from this much closer than visibilityDistance  # LoCoBot camera: 30 deg up, 60 deg down
# the LoCoBot's actions (agentMode="locobot": no MoveLeft / MoveRight, no Crouch / Stand) and the queries
ACTIONS = ("MoveAhead", "MoveBack", "RotateLeft", "RotateRight", "LookUp", "LookDown",
           "TeleportFull", "Teleport", "GetReachablePositions", "GetShortestPath", "GetShortestPathToPoint",
           "Pass", "Done", "Stop", "SetObjectFilter", "ResetObjectFilter", "ObjectNavExpertAction",
           "RandomizeMaterials")
# ai2thor.controller.Controller's build, server and display keywords: accepted and kept in
# `initialization_parameters`, meaningless offline (no Unity build, no server, no display)
BUILD_KEYS = ("quality", "fullscreen", "headless", "port", "start_unity", "local_executable_path", "local_build",
              "x_display", "host", "image_dir", "save_image_per_frame", "depth_format", "add_depth_noise",
              "download_only", "include_private_scenes", "server_class", "server_type", "gpu_device", "platform",
              "commit_id", "branch", "server_timeout", "server_start_timeout", "makeAgentsVisible",
              "renderInstanceSegmentation", "renderSemanticSegmentation", "renderNormalsImage",
              "renderObjectImage", "renderClassImage", "renderFlowImage", "agentCount")


class SimulatorError(ObjnavError, ValueError):
    """A bad controller argument or an unknown scene."""


class _InvalidCall(Exception):
    """An action call AI2-THOR rejects with an error code (and `step` raises ValueError for)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class Event:
    """What one action returns, as `ai2thor.server.Event` names it. The frames are rendered when
    first read: most events of a reset (the scene's Initialize, a reachability query) are never
    looked at, and their frames cost nothing."""

    # what ai2thor.server.Event holds when those images were not asked for (the embedded renderer
    # makes RGB and depth only, and refuses the flags that ask for more): None, or empty and read-only
    normals_frame = flow_frame = None
    instance_segmentation_frame = semantic_segmentation_frame = None
    instance_detections2D = None
    instance_masks = class_masks = class_detections2D = MappingProxyType({})
    color_to_object_id = object_id_to_color = MappingProxyType({})
    third_party_camera_frames = third_party_depth_frames = third_party_normals_frames = ()
    third_party_flows_frames = third_party_instance_masks = third_party_class_masks = ()
    third_party_semantic_segmentation_frames = third_party_instance_segmentation_frames = ()

    def __init__(self, metadata: dict | None, frame: np.ndarray | None = None, depth_frame: np.ndarray | None = None,
                 render=None, describe=None) -> None:
        """`describe` (with `metadata` None): makes the metadata when it is first read, as a scene's
        Initialize event, which a reset's teleport follows at once, mostly is not."""
        if describe is None:
            self.metadata = metadata
        self._describe = describe
        self._frames = None if render is not None else (frame, depth_frame)
        self._render = render

    def __getattr__(self, name: str):  # only for what the instance lacks: a described event's metadata
        describe = self.__dict__.get("_describe")
        if name != "metadata" or describe is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        self.metadata, self._describe = describe(), None
        return self.metadata

    def _get(self) -> tuple:
        if self._frames is None:
            self._frames, self._render = self._render(), None
        return self._frames

    @property
    def frame(self) -> np.ndarray:
        return self._get()[0]

    @property
    def depth_frame(self) -> np.ndarray | None:
        return self._get()[1]

    @property
    def screen_width(self) -> int:
        return self.metadata["screenWidth"]

    @property
    def screen_height(self) -> int:
        return self.metadata["screenHeight"]

    @property
    def cv2img(self) -> np.ndarray:
        return self.frame[..., ::-1]

    @property
    def events(self) -> list["Event"]:
        """One event per agent, as a multi-agent AI2-THOR event has: this one (one agent)."""
        return [self]


@dataclass(frozen=True)
class ControllerOptions:
    """The challenge's `initialize` keys the embedded simulator honours, checked once."""

    width: int = 224
    height: int = 224
    gridSize: float = 0.25
    rotateStepDegrees: float = 30.0
    visibilityDistance: float = 1.0
    fieldOfView: float = 63.453
    agentMode: str = "locobot"
    agentType: str = "stochastic"
    movementGaussianSigma: float = 0.005
    rotateGaussianSigma: float = 0.5
    renderDepthImage: bool = False
    continuousMode: bool = True
    snapToGrid: bool = False

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            _check(isinstance(value, int) and not isinstance(value, bool) and 16 <= value <= 4096,
                   f"{name} must be an int in [16, 4096], got {value!r}")
        _check(self.gridSize == 0.25, f"gridSize must be 0.25 (the embedded grid), got {self.gridSize!r}")
        for name in ("rotateStepDegrees", "visibilityDistance"):
            value = getattr(self, name)
            _check(_number(value) and math.isfinite(value) and value > 0, f"{name} must be a positive number, got {value!r}")
        _check(_number(self.fieldOfView) and 0 < self.fieldOfView < 180,
               f"fieldOfView must be in (0, 180) degrees, got {self.fieldOfView!r}")
        _check(self.agentMode == "locobot", f"agentMode must be 'locobot' (the RoboTHOR agent), got {self.agentMode!r}")
        _check(self.agentType in ("stochastic", "deterministic"),
               f"agentType must be 'stochastic' or 'deterministic', got {self.agentType!r}")
        for name in ("movementGaussianSigma", "rotateGaussianSigma"):
            value = getattr(self, name)
            _check(_number(value) and value >= 0, f"{name} must be >= 0, got {value!r}")
        for name in ("renderDepthImage", "continuousMode", "snapToGrid"):
            _check(isinstance(getattr(self, name), bool), f"{name} must be True or False, got {getattr(self, name)!r}")
        _check(self.continuousMode, "continuousMode=False is not supported; the challenge uses continuousMode=True")


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check(ok: bool, what: str) -> None:
    if not ok:
        raise SimulatorError(f"EmbeddedController: {what}")


@dataclass
class LoadedScene:
    scene: Scene
    nav: Navigation
    renderer: Renderer
    visibility: SceneVisibility
    centres: np.ndarray  # (n_obj, 3)
    static_objects: list[dict]
    goal_cache: dict
    field_cache: dict


def _xyz(x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


class EmbeddedController:
    """A deterministic, CPU-only ObjectNav simulator speaking AI2-THOR's controller API."""

    def __init__(self, scene: "str | Scene | None" = None, *, seed: int = 0, dataset_dir: str | Path | None = None,
                 scene_cache: dict | None = None, frame_cache_bytes: int = FRAME_CACHE_BYTES,
                 **initialize: object) -> None:
        """`scene_cache`: a dict shared by controllers of one process (and thread), so each scene is
        built, and its goal and distance fields computed, once for all of them. `frame_cache_bytes`:
        the frames each scene's renderer keeps for poses drawn again (`render.FRAME_CACHE_BYTES`;
        0 keeps the last frame only), set by the controller that loads the scene first."""
        _check(isinstance(seed, int) and not isinstance(seed, bool), f"seed must be an int, got {seed!r}")
        _check(isinstance(frame_cache_bytes, int) and not isinstance(frame_cache_bytes, bool)
               and frame_cache_bytes >= 0, f"frame_cache_bytes must be a whole number of bytes from 0, "
                                           f"got {frame_cache_bytes!r}")
        self.frame_cache_bytes = frame_cache_bytes
        # what the caller passed, as AI2-THOR keeps it (clients write into it, e.g. the challenge's episode id)
        self.initialization_parameters: dict = {"scene": scene if isinstance(scene, str) else None, **initialize}
        self._configure(ControllerOptions(**self._options_from(initialize)))
        self.seed = seed
        self.dataset_dir = Path(dataset_dir) if dataset_dir is not None else None
        self.set_noise_seed(seed)
        self._materials = np.random.default_rng([seed, 1])  # RandomizeMaterials' colours, apart from motion noise
        self._scenes: dict[tuple, LoadedScene] = {} if scene_cache is None else scene_cache
        self._visible = np.zeros(0, bool)
        self._object_filter: frozenset | None = None  # SetObjectFilter's ids: metadata lists only these
        self.last_event: Event | None = None
        self.reset(scene or DEFAULT_SCENE)

    @staticmethod
    def _options_from(keys: dict) -> dict:
        """The keys the embedded simulator honours; AI2-THOR's build and server keys are accepted and dropped."""
        known = {f.name for f in fields(ControllerOptions)}
        unknown = sorted(set(keys) - known - set(BUILD_KEYS))
        _check(not unknown, f"unknown initialize key(s) {unknown}; known: {', '.join(sorted(known))} (and "
                            "ai2thor.controller.Controller's build and server keys, which do nothing offline)")
        agents = keys.get("agentCount", 1)
        _check(agents == 1, f"agentCount must be 1 (the embedded simulator has one agent), got {agents!r}")
        for name in ("renderInstanceSegmentation", "renderSemanticSegmentation", "renderNormalsImage",
                     "renderObjectImage", "renderClassImage", "renderFlowImage"):
            _check(not keys.get(name), f"{name}=True: the embedded renderer makes RGB and depth frames only")
        return {k: v for k, v in keys.items() if k in known}

    def _configure(self, opts: ControllerOptions) -> None:
        self.options = opts
        self.width, self.height = opts.width, opts.height
        self.grid_size = opts.gridSize
        self.rotate_step = float(opts.rotateStepDegrees)
        self.visibility_distance = float(opts.visibilityDistance)
        self.fov = float(opts.fieldOfView)
        self.stochastic = opts.agentType == "stochastic"
        self.move_sigma = float(opts.movementGaussianSigma)
        self.rotate_sigma = float(opts.rotateGaussianSigma)
        self.render_depth = opts.renderDepthImage
        self.snap_to_grid = opts.snapToGrid
        self._tan_h = math.tan(math.radians(horizontal_fov(self.fov, self.width, self.height)) / 2)
        self._tan_v = math.tan(math.radians(self.fov) / 2)

    # ----- scenes -----
    def _build_scene(self, name: str) -> Scene:
        if not isinstance(name, str):
            raise SimulatorError(f"scene must be a name or a Scene, got {name!r}")
        if name.startswith("Procedural_"):
            from objnav_data.sim.procedural import generate_scene

            try:
                return generate_scene(name)
            except ObjnavError as exc:
                raise SimulatorError(str(exc)) from None
        if name.startswith("FloorPlan_"):
            from objnav_data.dataset.episodes import default_dataset_dir
            from objnav_data.sim.robothor import approximate_scene

            root = self.dataset_dir or default_dataset_dir()
            if root is None:
                raise SimulatorError(f"scene {name!r} needs dataset_dir=DIR holding the RoboTHOR SPLIT/episodes files")
            return approximate_scene(name, root)
        raise SimulatorError(f"unknown scene {name!r}; use Procedural_Train<k>, Procedural_Val<k>, "
                             "or a RoboTHOR FloorPlan_* name with dataset_dir")

    def _load(self, name: "str | Scene") -> LoadedScene:
        key = (name.name if isinstance(name, Scene) else name, self.width, self.height, self.fov, self.render_depth,
               str(self.dataset_dir))
        if isinstance(name, Scene):  # a scene built in code (tests, custom layouts)
            scene = name
        elif key in self._scenes:
            return self._scenes[key]
        else:
            scene = self._build_scene(name)
        nav = build_navigation(scene)
        centres = np.array([o.position for o in scene.objects], dtype=np.float64).reshape(-1, 3)
        static = [{"objectId": o.object_id, "objectType": o.object_type, "name": o.object_id.replace("|", "_"),
                   "position": _xyz(*o.position), "rotation": _xyz(0, 0, 0)} for o in scene.objects]
        renderer = Renderer(scene, self.width, self.height, self.fov, self.render_depth, self.frame_cache_bytes)
        loaded = LoadedScene(scene, nav, renderer, scene_visibility(scene, centres, self._tan_h, self._tan_v), centres,
                             static, {}, {})
        self._scenes[key] = loaded
        return loaded

    @property
    def scene(self) -> Scene:
        return self._cur.scene

    @property
    def navigation(self) -> Navigation:
        return self._cur.nav

    def reset(self, scene: "str | Scene | None" = None, **initialize: object) -> Event:
        """Open `scene` (default: the current one) with the agent at its start, yaw 0, horizon 0;
        `initialize` keys (e.g. `visibilityDistance=1.5`) change the settings first, as AI2-THOR's reset does."""
        if initialize:
            self._configure(ControllerOptions(**{**{f.name: getattr(self.options, f.name)
                                                    for f in fields(ControllerOptions)},
                                                 **self._options_from(initialize)}))
            self.initialization_parameters.update(initialize)
        self._cur = self._load(scene or self._cur.scene.name)
        s = self._cur.scene
        x, z = s.start_hint
        self.x, self.z, self.yaw, self.horizon = float(x), float(z), 0.0, 0.0
        self.y = AGENT_HEIGHT  # reported as a teleport gave it (AI2-THOR echoes the float it was sent)
        self._visible = np.zeros(len(s.objects), bool)
        self._visible_stale = True  # the Initialize event's visibility is made only when it is read
        self._object_filter = None  # a scene starts unfiltered (and with its own materials: _load's renderer)
        self._expert = ExpertMemory()
        # an env's reset teleports at once: made at once, this event's metadata cost an env reset (8 scenes, 88%
        # of resets opening another) 56k of its 917k instructions
        cur, pose, view = self._cur, (self.x, self.y, self.z, self.yaw, self.horizon), self._view()

        def describe() -> dict:
            visible = _visible_at(cur, pose, view[3], np.zeros(len(s.objects), bool))
            return _metadata(cur, pose, view, visible, "Initialize", True, "", None, "", None)
        self.last_event = Event(None, render=self._draw_here(), describe=describe)
        return self.last_event

    def _view(self) -> tuple:
        """(width, height, fov, visibility distance): what an event's metadata takes from the settings."""
        return self.width, self.height, self.fov, self.visibility_distance

    def get_state(self) -> dict:
        """Scene, pose and noise generator: with `set_state`, a controller continues exactly."""
        return {"scene": self._cur.scene.name, "x": self.x, "y": self.y, "z": self.z, "yaw": self.yaw,
                "horizon": self.horizon, "rng": self.rng.bit_generator.state}

    def set_state(self, state: dict) -> Event:
        if state["scene"] != self._cur.scene.name:
            self.reset(state["scene"])
        self.x, self.z, self.yaw, self.horizon = state["x"], state["z"], state["yaw"], state["horizon"]
        self.y = state.get("y", AGENT_HEIGHT)
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = state["rng"]
        return self._emit("Pass", True, "", None)

    def set_noise_seed(self, seed: int) -> None:
        """Restart the movement and rotation noise from `seed` (per episode, for re-simulation)."""
        self._rng, self._rng_seed = None, seed

    @property
    def rng(self) -> np.random.Generator:
        """The movement and rotation noise, made from the seed at its first draw: making a generator
        takes ~40 us, a fifth of a reset, and the episodes of an agent that stops at once never draw."""
        if self._rng is None:
            self._rng = np.random.default_rng(self._rng_seed)
        return self._rng

    @rng.setter
    def rng(self, generator: np.random.Generator) -> None:
        self._rng = generator

    def stop(self) -> None:
        self._scenes = {}  # drop this controller's hold; a shared cache stays with the others

    def __enter__(self) -> "EmbeddedController":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----- actions -----
    def step(self, action: str | dict | None = None, **params: object) -> Event:
        """One action, as `ai2thor.controller.Controller.step` takes it (a name and keywords, or a dict)."""
        if isinstance(action, dict):
            params = {**action, **params}
            action = params.pop("action", None)
        raise_for_failure = params.pop("raise_for_failure", False)
        params.pop("renderImage", None)  # frames are rendered when read: there is nothing to skip
        if isinstance(params.get("rotation"), (int, float)) and not isinstance(params["rotation"], bool):
            params["rotation"] = {"x": 0.0, "y": params["rotation"], "z": 0.0}  # as ai2thor's step converts it
        code = ""
        try:
            agent = params.pop("agentId", 0)  # AI2-THOR's multi-agent form; the one agent is 0
            if agent != 0:
                raise _InvalidCall("InvalidArgument", f"agentId {agent!r}: the embedded simulator has one agent (0)")
            ok, error, ret = self._dispatch(action, params)
        except _InvalidCall as exc:
            ok, error, ret, code = False, str(exc), None, exc.code
        event = self._emit(action, ok, error, ret, code)
        if not ok and code:
            raise ValueError(error)
        if not ok and raise_for_failure:
            raise RuntimeError(error)
        return event

    def _dispatch(self, action: object, p: dict) -> tuple[bool, str, object]:
        """(success, error message, actionReturn) of one action, by the handler table."""
        handler = _HANDLERS.get(action) if isinstance(action, str) else None
        if handler is None:
            raise _InvalidCall("InvalidAction", f"Invalid action: {action!r}; the embedded LoCoBot knows "
                                                f"{', '.join(ACTIONS)}")
        name, allowed = handler
        unknown = set(p) - set(allowed)
        if unknown:
            raise _InvalidCall("InvalidArgument", f"{action}: unknown parameter(s) {sorted(unknown)}; it takes "
                                                  f"{list(allowed)}")
        try:
            return getattr(self, name)(action, p)
        except KeyError as exc:
            raise _InvalidCall("MissingArguments", f"{action}: missing argument {exc}") from None
        except (TypeError, ValueError) as exc:
            raise _InvalidCall("InvalidArgument", f"{action}: invalid arguments: {exc}") from None

    def _act_move(self, action: str, p: dict) -> tuple[bool, str, None]:
        m = _positive(p.get("moveMagnitude", self.grid_size), "moveMagnitude")
        return self._move(m, 0.0 if action == "MoveAhead" else 180.0)

    def _act_rotate(self, action: str, p: dict) -> tuple[bool, str, None]:
        d = _finite(p.get("degrees", self.rotate_step), "degrees")
        if self.stochastic:
            d += self.rng.normal(0.0, self.rotate_sigma)
        self.yaw = (self.yaw + (d if action == "RotateRight" else -d)) % 360.0
        return True, "", None

    def _act_look(self, action: str, p: dict) -> tuple[bool, str, None]:
        d = _finite(p.get("degrees", 30.0), "degrees")
        h = self.horizon + (d if action == "LookDown" else -d)
        self.horizon = min(max(h, HORIZON_MIN), HORIZON_MAX)  # clamped, as AI2-THOR does: 30 deg up, 60 down
        return True, "", None

    def _act_teleport(self, action: str, p: dict) -> tuple[bool, str, None]:
        if "position" in p:
            pos = p["position"]
            x, z = _finite(pos["x"], "position.x"), _finite(pos["z"], "position.z")
        else:
            x, z = _finite(p["x"], "x"), _finite(p["z"], "z")
        rot = p.get("rotation", self.yaw)
        yaw = _finite(rot["y"] if isinstance(rot, dict) else rot, "rotation")
        horizon = _finite(p.get("horizon", self.horizon), "horizon")
        if not HORIZON_MIN - 1e-6 <= horizon <= HORIZON_MAX + 1e-6:
            return False, f"{action}: horizon {horizon:g} outside [{HORIZON_MIN:g}, {HORIZON_MAX:g}]", None
        forced = p.get("forceAction", p.get("force_action", False))  # AI2-THOR: place it even where it collides
        if not (self._cur.nav.valid(x, z) or (forced and self._inside(x, z))):
            return False, f"{action}: position ({x:.3f}, {z:.3f}) is not a valid agent position", None
        self.x, self.z, self.yaw, self.horizon = x, z, yaw % 360.0, horizon
        given = pos.get("y") if "position" in p else p.get("y")
        self.y = AGENT_HEIGHT if given is None else _finite(given, "y")
        self._expert = ExpertMemory()  # a new start: the expert forgets blocked moves
        return True, "", None

    def _inside(self, x: float, z: float) -> bool:
        i, j = self.scene.cell_of(x, z)
        return 0 <= i < self.scene.shape[0] and 0 <= j < self.scene.shape[1]

    def _act_expert(self, action: str, p: dict) -> tuple[bool, str, object]:
        """AI2-THOR's ObjectNavExpertAction: the next action of a shortest path to a visible
        `objectType` (None once one is in view, or when the expert gives up looking)."""
        target = p["objectType"]
        targets = self._matching("type", target)
        if not targets:
            return False, f"ObjectNavExpertAction: no object of type {target!r} in the scene", None
        if self._visible_stale:  # the last event was a reset's, its visibility not made yet
            _visible_at(self._cur, (self.x, self.y, self.z, self.yaw, self.horizon), self.visibility_distance,
                        self._visible)
            self._visible_stale = False
        if self._visible[targets].any():
            return True, "", None
        name = expert_action(self, target, self.last_event.metadata, self._cur.static_objects, self._expert,
                             can_look=True)
        return True, "", None if name == "Stop" else name

    def _act_randomize_materials(self, action: str, p: dict) -> tuple[bool, str, None]:
        """AI2-THOR's RandomizeMaterials: new wall, furniture and floor colours until the next reset
        (objects keep theirs), drawn from the controller's own material generator."""
        cur = self._cur
        s = cur.scene
        palette = self._materials.uniform(0.3, 0.9, size=s.palette.shape[:1] + (1, 3)).astype(np.float32)
        palette = np.concatenate([palette, palette * 0.9], axis=1)
        floors = self._materials.uniform(0.35, 0.8, size=s.floor_palette.shape).astype(np.float32)
        looks = replace(s, palette=palette, floor_palette=floors)
        renderer = Renderer(looks, self.width, self.height, self.fov, self.render_depth, self.frame_cache_bytes)
        self._cur = replace(cur, renderer=renderer)
        return True, "", None

    def _act_reachable(self, action: str, p: dict) -> tuple[bool, str, list]:
        if "gridSize" in p and p["gridSize"] != self.grid_size:
            return False, f"GetReachablePositions: gridSize {p['gridSize']!r}; the embedded grid is {self.grid_size}", None
        return True, "", [_xyz(x, AGENT_HEIGHT, z) for x, z in self._cur.nav.reachable_positions()]

    def _start_of(self, p: dict) -> tuple[float, float]:
        start = p.get("position")
        return (self.x, self.z) if start is None else (_finite(start["x"], "x"), _finite(start["z"], "z"))

    def _act_path_to_object(self, action: str, p: dict) -> tuple[bool, str, object]:
        sx, sz = self._start_of(p)
        if "objectId" in p:
            kind, value, what = "id", p["objectId"], "with objectId"
        elif "objectType" in p:
            kind, value, what = "type", p["objectType"], "of type"
        else:
            raise KeyError("objectType or objectId")
        objects = self._matching(kind, value)
        if not objects:
            return False, f"GetShortestPath: no object {what} {value!r} in the scene", None
        # a NavMesh path ends on its target: here on the object's nearest approach point, if it has them
        ends = [q for i in objects for q in self.scene.objects[i].approach]
        return self._path(("approach", kind, value), sx, sz, ends=ends)

    def _act_path_to_point(self, action: str, p: dict) -> tuple[bool, str, object]:
        sx, sz = self._start_of(p)
        target = p["target"] if "target" in p else {"x": p["x"], "z": p["z"]}
        tx, tz = _finite(target["x"], "target.x"), _finite(target["z"], "target.z")
        return self._path(("point", round(tx, 3), round(tz, 3)), sx, sz, goal=(tx, tz))

    def _act_pass(self, action: str, p: dict) -> tuple[bool, str, None]:
        return True, "", None

    def _act_filter(self, action: str, p: dict) -> tuple[bool, str, None]:
        """AI2-THOR's SetObjectFilter / ResetObjectFilter: which objects `metadata["objects"]` lists
        (visibility is still computed for all; the filter only shortens the list)."""
        if action == "ResetObjectFilter":
            self._object_filter = None
            return True, "", None
        ids = p.get("objectIds")
        if not isinstance(ids, (list, tuple)) or not all(isinstance(i, str) for i in ids):
            raise ValueError("SetObjectFilter needs objectIds, a list of object ids")
        self._object_filter = frozenset(ids)
        return True, "", None

    def _move(self, magnitude: float, turn: float) -> tuple[bool, str, None]:
        forward, lateral = magnitude, 0.0
        if self.stochastic:
            forward += self.rng.normal(0.0, self.move_sigma)
            lateral = self.rng.normal(0.0, self.move_sigma)
        a = math.radians(self.yaw + turn)
        nx = self.x + forward * math.sin(a) + lateral * math.cos(a)
        nz = self.z + forward * math.cos(a) - lateral * math.sin(a)
        if self.snap_to_grid:
            nx, nz = round(nx / self.grid_size) * self.grid_size, round(nz / self.grid_size) * self.grid_size
        if not self._cur.nav.segment_clear(self.x, self.z, nx, nz):
            return False, "Collided with an obstacle: the move is blocked", None
        self.x, self.z = nx, nz
        return True, "", None

    # ----- goals and paths -----
    def goal_cells(self, key: tuple) -> np.ndarray:
        """(nz, nx) bool: reachable cells from whose centre the goal object can be seen.

        Seen facing it, at one of the four horizons, from `visibilityDistance - GOAL_MARGIN`
        (or, where no cell qualifies, from `visibilityDistance`); an object seen from nowhere
        gets its closest reachable cells, as a NavMesh path ends at the closest point.
        """
        return self._goal(key)[0]

    def goal_in_view(self, key: tuple) -> bool:
        """Whether some object of `key` can be seen from a reachable cell: if not, no agent can
        succeed (its goal cells are then the nearest ones, where it stays out of view)."""
        return self._goal(key)[1]

    def _goal(self, key: tuple) -> tuple[np.ndarray, bool]:
        cur = self._cur
        if key in cur.goal_cache:
            return cur.goal_cache[key]
        s = cur.scene
        goal = np.zeros(s.shape, bool)
        cells, cx, cz = self._reachable_centres()
        out = np.zeros(len(s.objects), bool)
        any_seen = False
        for o in self._matching(*key):
            ox, oy, oz = cur.centres[o]
            d = np.hypot(cx - ox, cz - oz)
            found = False
            # first with a margin, so a pose a few centimetres off the cell centre still sees it
            for reach in (self.visibility_distance - GOAL_MARGIN, self.visibility_distance):
                for n in np.flatnonzero(d <= reach + 0.3):
                    yaw = math.atan2(ox - cx[n], oz - cz[n])
                    for h in (0.0, 30.0, 60.0, -30.0):
                        cur.visibility.visible(cx[n], AGENT_HEIGHT, cz[n], yaw, math.radians(h), reach, out)
                        if out[o]:
                            goal[cells[n, 0], cells[n, 1]] = True
                            found = True
                            break
                if found:
                    break
            any_seen |= found
            if not found and len(d):  # nowhere to see it from: the closest reachable cells (NavMesh style)
                goal[self._nearest_cells(cells, d)] = True
        cur.goal_cache[key] = goal, any_seen
        return goal, any_seen

    def _matching(self, kind: str, value: str) -> list[int]:
        """Indices of the scene's objects of type `value` (kind "type") or with id `value` ("id")."""
        return [i for i, o in enumerate(self.scene.objects) if (o.object_type if kind == "type" else o.object_id) == value]

    def _reachable_centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cells (n, 2) as (row, col), their centres' x, z) of the reachable grid."""
        s = self.scene
        cells = np.argwhere(self._cur.nav.reachable)
        return cells, s.origin[0] + cells[:, 1] * s.cell, s.origin[1] + cells[:, 0] * s.cell

    def _nearest_cells(self, cells: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the reachable cells within a cell of the nearest (`d`: their distances to an object)."""
        near = d <= d.min() + self.scene.cell
        return cells[near, 0], cells[near, 1]

    def approach_sources(self, kind: str, value: str) -> np.ndarray:
        """Where AI2-THOR's GetShortestPath to an object ends (not the goal cells success uses): the
        object's approach points, or, for an object without them, the reachable cells nearest it."""
        s, nav = self.scene, self._cur.nav
        sources = np.full(s.shape, np.inf)
        cells, cx, cz = self._reachable_centres()
        for i in self._matching(kind, value):
            o = s.objects[i]
            for x, z in o.approach:
                sources = np.minimum(sources, planner.point_sources(nav, x, z))
            if not o.approach and len(cells):
                sources[self._nearest_cells(cells, np.hypot(cx - o.position[0], cz - o.position[2]))] = 0.0
        return sources

    def distance_field(self, key: tuple) -> tuple[np.ndarray, np.ndarray]:
        """(field, sources) for a key: ("type", T) or ("id", objectId) for the goal cells (where the
        object is seen: success, the geodesic reward), ("approach", "type"|"id", value) for where
        AI2-THOR's GetShortestPath ends, or ("point", x, z)."""
        cur = self._cur
        if key not in cur.field_cache:
            if key[0] == "point":
                sources = planner.point_sources(cur.nav, key[1], key[2])
            elif key[0] == "approach":
                sources = self.approach_sources(key[1], key[2])
            else:
                sources = np.where(self.goal_cells(key), 0.0, np.inf)
            cur.field_cache[key] = (planner.distance_field(cur.nav, sources), sources)
        return cur.field_cache[key]

    def geodesic_distance(self, object_type: str, x: float | None = None, z: float | None = None) -> float:
        """Metres from (x, z) (default: the agent) to the nearest cell that sees `object_type`."""
        field, _ = self.distance_field(("type", object_type))
        return planner.distance_at(self._cur.nav, field, self.x if x is None else x, self.z if z is None else z)

    def shortest_path(self, object_type: str, x: float | None = None,
                      z: float | None = None) -> list[tuple[float, float]] | None:
        """Corners (x, z) of the shortest path to a cell that sees `object_type`; no frame rendered."""
        field, sources = self.distance_field(("type", object_type))
        return planner.path_corners(self._cur.nav, field, sources, self.x if x is None else x,
                                    self.z if z is None else z)

    def _path(self, key: tuple, sx: float, sz: float, goal: tuple[float, float] | None = None,
              ends: list | None = None) -> tuple[bool, str, object]:
        """The corners down `key`'s field from (sx, sz): on to `goal` (a point query: the path is
        pulled taut through it), or to the nearest of `ends` after the source cell reached (an
        object's approach points: where the dataset's paths ended, appended as they are)."""
        field, sources = self.distance_field(key)
        corners = planner.path_corners(self._cur.nav, field, sources, sx, sz, goal)
        if corners is None:
            return False, f"no path from ({sx:.2f}, {sz:.2f}) to {key[1:]}", None
        if ends:
            end = min(ends, key=lambda q: math.dist(q, corners[-1]))
            if math.dist(end, corners[-1]) > 1e-6:
                corners.append(end)
        return True, "", {"corners": [_xyz(x, 0.0, z) for x, z in corners]}

    # ----- observation -----
    def _emit(self, action: object, ok: bool, error: str, ret: object, code: str = "") -> Event:
        cur, pose = self._cur, (self.x, self.y, self.z, self.yaw, self.horizon)
        _visible_at(cur, pose, self.visibility_distance, self._visible)
        self._visible_stale = False
        metadata = _metadata(cur, pose, self._view(), self._visible, action, ok, error, ret, code, self._object_filter)
        self.last_event = Event(metadata, render=self._draw_here())
        return self.last_event

    def clear_frame_cache(self) -> None:
        """Forget the frames the renderers of every scene loaded here keep (those of other controllers
        sharing the scene cache too): what was drawn is drawn again. For measurements that replay the
        same poses and must pay for drawing them each time."""
        for loaded in {id(s.renderer): s.renderer for s in (*self._scenes.values(), self._cur)}.values():
            loaded.clear_cache()

    def _draw_here(self) -> partial:
        """The (rgb, depth) of the current pose, to call when an event's frame is first read: read-only,
        as AI2-THOR's frames are, and the same arrays again for a pose the renderer has cached."""
        return partial(self._cur.renderer.render, self.x, self.z, AGENT_HEIGHT, self.yaw, self.horizon)


def _visible_at(cur: LoadedScene, pose: tuple, distance: float, out: np.ndarray) -> np.ndarray:
    """Each object's visibility from the agent at `pose` (x, y, z, yaw, horizon), into `out`."""
    x, _, z, yaw, horizon = pose
    cur.visibility.visible(x, AGENT_HEIGHT, z, math.radians(yaw), math.radians(horizon), distance, out)
    return out


def _metadata(cur: LoadedScene, pose: tuple, view: tuple, visible: np.ndarray, action: object, ok: bool, error: str,
              ret: object, code: str, object_filter: frozenset | None) -> dict:
    """An event's metadata, as AI2-THOR names it: the agent at `pose` (x, y, z, yaw, horizon), the
    objects with their visibility, the settings in `view` (`EmbeddedController._view`)."""
    x, y, z, yaw, horizon = pose
    d = _distances(cur.centres, x, AGENT_HEIGHT, z).tolist()
    objects = []  # each object's dict copied, its two fields set: 24 objects in 5.7 us, 8.3 with {**o, ...}
    for o, v, dist in zip(cur.static_objects, visible.tolist(), d):
        o = o.copy()
        o["visible"], o["distance"] = v, dist
        objects.append(o)
    if object_filter is not None:
        objects = [o for o in objects if o["objectId"] in object_filter]
    return {
        "agent": {"name": "agent", "position": _xyz(x, y, z),
                  "rotation": _xyz(0.0, yaw, 0.0), "cameraHorizon": horizon, "isStanding": True},
        "cameraPosition": _xyz(x, y, z),
        "objects": objects,
        "lastAction": action,
        "lastActionSuccess": ok,
        "errorMessage": error,
        "errorCode": code,
        "actionReturn": ret,
        "sceneName": cur.scene.name,
        "screenWidth": view[0],
        "screenHeight": view[1],
        "fov": view[2],
    }


@numba.njit(cache=True)
def _distances(centres: np.ndarray, x: float, y: float, z: float) -> np.ndarray:
    out = np.empty(centres.shape[0])
    for i in range(centres.shape[0]):
        out[i] = math.sqrt((centres[i, 0] - x) ** 2 + (centres[i, 1] - y) ** 2 + (centres[i, 2] - z) ** 2)
    return out


def _finite(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _positive(value: object, name: str) -> float:
    v = _finite(value, name)
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {v!r}")
    return v


# action -> (handler method, the parameters it takes)
_MOVE = ("moveMagnitude", "forceAction")
_TURN = ("degrees", "forceAction")
_PATH_TO_OBJECT = ("objectType", "objectId", "position", "rotation", "allowedError")
_HANDLERS: dict[str, tuple[str, tuple[str, ...]]] = {
    **{a: ("_act_move", _MOVE) for a in ("MoveAhead", "MoveBack")},
    **{a: ("_act_rotate", _TURN) for a in ("RotateLeft", "RotateRight")},
    **{a: ("_act_look", _TURN) for a in ("LookUp", "LookDown")},
    **{a: ("_act_teleport", ("x", "y", "z", "position", "rotation", "horizon", "standing", "forceAction",
                             "force_action")) for a in ("TeleportFull", "Teleport")},
    "ObjectNavExpertAction": ("_act_expert", ("objectType",)),
    "RandomizeMaterials": ("_act_randomize_materials", ()),
    "GetReachablePositions": ("_act_reachable", ("gridSize",)),
    "GetShortestPath": ("_act_path_to_object", _PATH_TO_OBJECT),
    "GetShortestPathToPoint": ("_act_path_to_point", ("position", "rotation", "target", "x", "y", "z",
                                                      "allowedError")),
    "Pass": ("_act_pass", ()),
    "Done": ("_act_pass", ()),
    "SetObjectFilter": ("_act_filter", ("objectIds",)),
    "ResetObjectFilter": ("_act_filter", ()),
    "Stop": ("_act_pass", ()),  # the LoCoBot's Stop: a no-op that succeeds (the task judges it, not the simulator)
}
