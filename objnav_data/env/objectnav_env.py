"""`ObjectNavEnv`: RoboTHOR ObjectNav as a gymnasium environment over any controller.

The controller is the embedded simulator or AI2-THOR (`make_controller`); both are driven
through AI2-THOR's API alone, plus two queries (`geodesic_distance`, `shortest_path`) that each
backend answers its own way. An episode ends at Stop (success: an object of the target type is
visible) or is truncated after `max_steps` actions. Rewards come from `objnav_data.env.rewards`;
what each observation was is handed on as typed records (`objnav_data.env.records`).

    env = make_env(split="val", reward="explore-till-seen-count")
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import gymnasium as gym
import numpy as np

from objnav_data.dataset.task import TARGET_INDEX, TARGET_TYPES
from objnav_data.env import rewards
from objnav_data.env.backends import make_controller
from objnav_data.env.config import MAX_DEPTH, EnvConfig, env_config
from objnav_data.env.episode_set import EpisodeFilter, EpisodeSet, dataset_episode_set, procedural_episode_set
from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord, TargetObject, info_dict
from objnav_data.env.visit_grid import VisitGrid, visit_grid
from objnav_data.errors import ObjnavError


def episode_set_for(config: EnvConfig) -> EpisodeSet:
    flt = EpisodeFilter(config.scenes, config.targets, config.difficulties)
    if config.dataset_dir is not None:
        return dataset_episode_set(config.dataset_dir, config.split, flt)
    if config.sim == "thor":
        raise ObjnavError("the thor backend needs dataset_dir (RoboTHOR episodes); procedural scenes are embedded-only")
    return procedural_episode_set(config.split, config.procedural_scenes, config.episodes_per_scene,
                                  config.seed, flt)


class ObjectNavEnv(gym.Env):
    """ObjectNav episodes over a controller; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, config: EnvConfig, controller, episodes: EpisodeSet, render_mode: str | None = None) -> None:
        self.config = config
        self.controller = controller
        self.episodes = episodes
        self.render_mode = render_mode
        self.action_names = config.action_names
        spaces = {"rgb": gym.spaces.Box(0, 255, (config.height, config.width, 3), np.uint8),
                  "goal": gym.spaces.Discrete(len(TARGET_TYPES))}
        if config.depth:
            spaces["depth"] = gym.spaces.Box(0.0, MAX_DEPTH, (config.height, config.width, 1), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Discrete(config.n_actions)
        self._grids: dict[str, VisitGrid] = {}
        self._target_idx: list[int] | None = None  # where the target's objects are in metadata["objects"]
        self._n_objects = 0
        self._targets_found: dict[tuple[str, str, int], list[int]] = {}  # (scene, type, n objects): indices
        self._order_pos = 0
        self._event = None
        self.episode = None  # the dataset Episode in progress
        self.intrinsic_inputs: dict | None = None
        w, h = config.width, config.height
        self._hfov = math.degrees(2 * math.atan(math.tan(math.radians(config.field_of_view) / 2) * w / h))

    # ----- episodes -----
    def _next_episode(self, options: dict | None) -> int:
        if options and "episode_id" in options:
            try:
                return self.episodes.by_id[options["episode_id"]]
            except KeyError:
                raise ObjnavError(f"no episode {options['episode_id']!r} in this environment's episode set") from None
        if options and "episode_index" in options:
            return _whole(options["episode_index"], "episode_index") % len(self.episodes)
        if self.config.order == "sequential":
            k = self._order_pos % len(self.episodes)
            self._order_pos += 1
            return k
        return int(self.np_random.integers(len(self.episodes)))

    def _grid(self) -> VisitGrid:
        scene = self._event.metadata["sceneName"]
        if scene not in self._grids:
            ev = self.controller.step(action="GetReachablePositions")
            pts = np.array([(p["x"], p["z"]) for p in ev.metadata["actionReturn"]])
            self._grids[scene] = visit_grid(pts)
        return self._grids[scene]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        k = self._next_episode(options)
        self._episode_k = k
        ep = self.episodes.episodes[k]
        self.episode, self.difficulty = ep, self.episodes.difficulty[k]
        if self.controller.last_event.metadata["sceneName"] != ep.scene:
            self.controller.reset(ep.scene)
        self.noise_seed = _whole(options["noise_seed"], "noise_seed", 0) if options and "noise_seed" in options \
            else int(self.np_random.integers(2**31 - 1))
        if hasattr(self.controller, "set_noise_seed"):  # the embedded simulator's noise, for re-simulation
            self.controller.set_noise_seed(self.noise_seed)
        x, y, z = ep.initial_position
        horizon = ep.initial_horizon if self.config.n_actions == 6 else 0.0
        self._event = self.controller.step(action="TeleportFull", position={"x": x, "y": y, "z": z},
                                           rotation={"x": 0.0, "y": ep.initial_orientation, "z": 0.0},
                                           horizon=horizon, standing=True)
        if not self._event.metadata["lastActionSuccess"]:
            raise ObjnavError(f"episode {ep.id}: start pose rejected by the simulator: "
                              f"{self._event.metadata['errorMessage']}")
        self.grid = self._grid()
        self._event = self.controller.last_event  # a reachability query is an event too, at the same pose
        self._start_objects = self._event.metadata["objects"]
        self._target_idx = None
        self.intrinsic_inputs = None
        self.counts = np.zeros(self.grid.n_grid, np.int32)
        self.observed = np.zeros(self.grid.n_grid, bool) if self.config.reward.needs_explored_area else None
        self.cell = self.grid.cell_of(x, z)
        self.counts[self.cell] = 1
        self.cells_visited = 1
        self.t = 0
        self.path_length = 0.0
        self.seen = self.target_visible()
        self.returns = 0.0
        self._pos = (x, z)
        self.geodesic = self._geodesic()
        if self.observed is not None:
            self._observe()
        self.terminated = self.truncated = False
        record = self._record(rewards.zero_breakdown(), 0.0, True, self.seen, 1)
        return self._obs(), info_dict(record, ep, start=self.episode_start())

    # ----- stepping -----
    @property
    def last_event(self):
        """The controller's event the current observation comes from (AI2-THOR's `Event`)."""
        return self._event

    def target_visible(self) -> bool:
        """Whether an object of the episode's target type is visible now (what Stop is judged on)."""
        objects = self._event.metadata["objects"]
        target = self.episode.object_type
        idx = self._target_indices(objects)
        visible = False
        for i in idx:  # (a loop, not any() over a generator: every env step)
            o = objects[i]
            if o["objectType"] != target:  # the list changed its order: find the targets again
                self._target_idx = None
                return self.target_visible()
            visible = visible or o["visible"]
        return visible

    def _target_indices(self, objects: list) -> list[int]:
        """Where the target type's objects are in `objects`: found once per scene and target, as a
        scene's list keeps its order (checked by the callers, by type, and here, by length)."""
        idx = self._target_idx
        if idx is None or len(objects) != self._n_objects:
            target = self.episode.object_type
            key = (self._event.metadata["sceneName"], target, len(objects))
            idx = self._targets_found.get(key)
            if idx is None or any(objects[i]["objectType"] != target for i in idx):
                idx = self._targets_found[key] = [i for i, o in enumerate(objects) if o["objectType"] == target]
            self._target_idx, self._n_objects = idx, len(objects)
        return idx

    def _geodesic(self) -> float | None:
        if self.config.sim == "embedded" or self.config.reward.needs_geodesic:
            return float(self.controller.geodesic_distance(self.episode.object_type, *self._pos))
        return None

    def _observe(self) -> float:
        a = self._event.metadata["agent"]
        seen = self.grid.observed(self._pos[0], self._pos[1], a["rotation"]["y"], a["cameraHorizon"], self._hfov,
                                  self.config.field_of_view, a["position"]["y"])
        before = int(self.observed.sum())
        self.observed |= seen
        return (int(self.observed.sum()) - before) / self.grid.n_grid

    def step(self, action):
        if self.terminated or self.truncated:
            raise ObjnavError("step() after the episode ended: call reset()")
        if not isinstance(action, (int, np.integer)) or not 0 <= action < len(self.action_names):
            action = _action_index(action, len(self.action_names))  # 0-d arrays; the rest is refused
        name = self.action_names[action]
        stop = name == "Stop"
        if not stop:  # Stop moves nothing: its view is the last one
            self._event = self.controller.step(action=name)
        m = self._event.metadata
        p = m["agent"]["position"]
        pos = (p["x"], p["z"])
        moved = pos != self._pos  # turns, looks, Stop and failed moves keep the cell and the geodesic
        if moved:
            self.path_length += math.hypot(pos[0] - self._pos[0], pos[1] - self._pos[1])
            self._pos = pos
            self.cell = self.grid.cell_of(*pos)
        visits = self.counts.item(self.cell) + 1  # (a Python int: numpy scalars cost more, every step)
        self.counts[self.cell] = visits
        self.cells_visited += visits == 1
        visible = self.target_visible()
        success = stop and visible
        geodesic = self._geodesic() if moved else self.geodesic
        d_geo = 0.0 if geodesic is None or self.geodesic is None or not math.isfinite(geodesic - self.geodesic) \
            else geodesic - self.geodesic
        d_explored = self._observe() if self.observed is not None else 0.0
        inputs = rewards.RewardInputs(self.t, success, visible, self.seen, visits, visits == 1, self.grid.n_grid,
                                    d_geo, d_explored)
        breakdown = rewards.env_reward(self.config.reward, inputs)
        reward = rewards.total(breakdown)
        self.intrinsic_inputs = rewards.intrinsic_inputs(self.config.reward, inputs) \
            if self.config.reward.intrinsic else None
        self.seen = self.seen or visible
        self.geodesic = geodesic
        self.t += 1
        self.returns += reward
        self.terminated = stop
        self.truncated = not stop and self.t >= self.config.max_steps
        record = self._record(breakdown, reward, bool(m["lastActionSuccess"]) if not stop else True, visible, visits)
        end = self.episode_end(success) if self.terminated or self.truncated else None
        return self._obs(), reward, self.terminated, self.truncated, info_dict(record, self.episode, end=end)

    # ----- observations and info -----
    def _obs(self) -> dict:
        """A fresh observation: the simulator's frames are read-only and shared (its renderer hands a
        pose's frame out again), and gymnasium's contract gives the caller data of its own each call."""
        obs = {"rgb": self._event.frame.copy(), "goal": TARGET_INDEX[self.episode.object_type]}
        if self.config.depth:
            obs["depth"] = np.minimum(self._event.depth_frame, MAX_DEPTH)[..., None].astype(np.float32, copy=False)
        return obs

    def _record(self, breakdown: dict, reward: float, last_success: bool, visible: bool, visits: int) -> StepRecord:
        a = self._event.metadata["agent"]
        position = a["position"]
        return StepRecord(  # positional, in the fields' order: half the cost of keywords, every env step
            self.t,  # step
            (position["x"], position["y"], position["z"]),  # position
            a["rotation"]["y"],  # rotation
            a["cameraHorizon"],  # horizon
            last_success,  # last_action_success
            bool(visible),  # target_visible
            self.seen,  # target_seen
            self.cell,  # cell
            visits,  # cell_visits
            self.cells_visited,  # cells_visited
            self.grid.n_grid,  # n_grid
            self.path_length,  # path_length
            self.geodesic,  # geodesic_distance
            reward,  # reward
            breakdown,  # reward_breakdown
            self.intrinsic_inputs)  # intrinsic_inputs

    def episode_start(self) -> EpisodeStart:
        """The episode in progress as it was set up at reset."""
        ep = self.episode
        objects = self._start_objects
        idx = self._target_indices(objects)
        if any(objects[i]["objectType"] != ep.object_type for i in idx):  # the list changed its order
            self._target_idx = None
            idx = self._target_indices(objects)
        targets = tuple(TargetObject(o["objectId"], o["objectType"],
                                     (o["position"]["x"], o["position"]["y"], o["position"]["z"]))
                        for o in (objects[i] for i in idx))
        return EpisodeStart(episode=ep, difficulty=self.difficulty,
                            start_horizon=ep.initial_horizon if self.config.n_actions == 6 else 0.0,
                            noise_seed=self.noise_seed, grid=self.grid, targets=targets, config=self.config)

    def episode_end(self, success: bool) -> EpisodeEnd:
        """The episode's metrics: success, SPL, shortest path length, difficulty, length, return."""
        return EpisodeEnd(success=bool(success), spl=spl(success, self.episode.shortest_path_length, self.path_length),
                          shortest_path_length=self.episode.shortest_path_length, difficulty=self.difficulty,
                          episode_length=self.t, return_total=self.returns,
                          ended_by="stop" if self.terminated else "max_steps")

    # ----- exact save and restore (for resuming training bit for bit) -----
    _STATE_FIELDS = ("_order_pos", "_episode_k", "noise_seed", "t", "cells_visited", "path_length", "seen",
                     "returns", "_pos", "geodesic", "terminated", "truncated", "intrinsic_inputs", "cell")

    @property
    def state(self) -> dict:
        """Everything an episode in progress depends on, the controller's included."""
        if not hasattr(self.controller, "get_state"):
            raise ObjnavError("exact save and restore needs the embedded simulator (AI2-THOR cannot restore its "
                              "physics state)")
        st = {k: getattr(self, k) for k in self._STATE_FIELDS}
        st.update(counts=self.counts.copy(), observed=None if self.observed is None else self.observed.copy(),
                  np_random=self.np_random.bit_generator.state, controller=self.controller.get_state())
        return st

    @state.setter
    def state(self, st: dict) -> None:
        for k in self._STATE_FIELDS:
            setattr(self, k, st[k])
        self.episode = self.episodes.episodes[st["_episode_k"]]
        self.difficulty = self.episodes.difficulty[st["_episode_k"]]
        rng = np.random.default_rng()
        rng.bit_generator.state = st["np_random"]
        self.np_random = rng
        self.controller.set_state(st["controller"])
        self._event = self.controller.last_event
        self.grid = self._grid()
        self._event = self.controller.set_state(st["controller"])  # the query moved nothing; re-emit the view
        self._start_objects = self._event.metadata["objects"]
        self._target_idx = None
        self.counts = st["counts"].copy()
        self.observed = None if st["observed"] is None else st["observed"].copy()

    def render(self):
        return self._event.frame if self._event is not None else None

    def close(self) -> None:
        if self.controller is not None:
            self.controller.stop()
            self.controller = None


def spl(success: bool, shortest: float | None, path: float) -> float:
    """S * l / max(p, l); a zero-length episode scores 1 only if the agent did not move."""
    if not success or shortest is None:
        return 0.0
    if shortest <= 0.0:
        return 1.0 if path < 1e-6 else 0.0
    return float(shortest / max(path, shortest))


def make_env(config: EnvConfig | None = None, render_mode: str | None = None, *, episodes: EpisodeSet | None = None,
             scene_cache: dict | None = None, **overrides) -> ObjectNavEnv:
    """Build the controller and the episode set for `config`, then the env. `episodes` and
    `scene_cache` let envs of one process share the episode set and the built scenes."""
    if config is None:
        config = env_config(**overrides)
    elif overrides:
        config = replace(config, **overrides)
    episodes = episodes if episodes is not None else episode_set_for(config)
    kwargs = config.controller_kwargs()
    if config.sim == "embedded":
        kwargs.update(seed=config.seed, dataset_dir=config.dataset_dir, scene_cache=scene_cache)
    controller = make_controller(config.sim, episodes.episodes[0].scene, **kwargs)
    return ObjectNavEnv(config, controller, episodes, render_mode=render_mode)


@dataclass(frozen=True)
class EnvFactory:
    """A picklable zero-argument env constructor for `gymnasium.vector.AsyncVectorEnv` workers."""

    config: EnvConfig
    worker: int = 0

    def __call__(self) -> ObjectNavEnv:
        return make_env(replace(self.config, seed=self.config.seed + 1000 * self.worker))


def robothor_env(**overrides) -> ObjectNavEnv:
    """ObjNav/RoboTHOR-v0: the challenge's val episodes on AI2-THOR at 640x480 (the 'thor' extra)."""
    from objnav_data.dataset.episodes import default_dataset_dir

    dataset = overrides.pop("dataset_dir", None) or default_dataset_dir()
    if dataset is None:
        raise ObjnavError("ObjNav/RoboTHOR-v0 needs dataset_dir: fetch with `objnav-data fetch robothor-2021`")
    defaults = dict(sim="thor", dataset_dir=str(dataset), split="val", width=640, height=480)
    return make_env(**{**defaults, **overrides})


def _action_index(action, n: int) -> int:
    """An action of Discrete(n) as an int; anything else (a float, -1, n) is refused, not cast or wrapped."""
    a = np.asarray(action)
    if a.shape != () or not np.issubdtype(a.dtype, np.integer) or not 0 <= int(a) < n:
        raise ObjnavError(f"action {action!r} is not in Discrete({n}): give an integer from 0 to {n - 1}")
    return int(a)


def _whole(value, name: str, low: int | None = None) -> int:
    """A reset option that must be a whole number (at least `low`)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or (low is not None and value < low):
        raise ObjnavError(f"reset option {name}={value!r}: must be a whole number"
                          + (f" of at least {low}" if low is not None else ""))
    return int(value)
