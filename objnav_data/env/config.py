"""`EnvConfig`: everything an `ObjectNavEnv` is made of, one typed dataclass with its
`RewardConfig`; loadable from YAML (`objnav_data.typed_config`) and saved with every recording."""

from __future__ import annotations

from dataclasses import dataclass, field

from objnav_data.dataset.task import DIFFICULTIES, MAX_STEPS, TARGET_TYPES
from objnav_data.env import rewards
from objnav_data.typed_config import check, from_dict, to_dict

ACTIONS_6 = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Stop")
ACTIONS_4 = ("MoveAhead", "RotateLeft", "RotateRight", "Stop")
CHALLENGE_FOV = 63.453048374758716
MAX_DEPTH = 50.0  # metres; depth frames are clipped here
SPLITS = ("train", "val", "test", "debug")


@dataclass(frozen=True)
class EnvConfig:
    """Everything an ObjectNavEnv is made of."""

    sim: str = "embedded"  # "embedded" | "thor"
    dataset_dir: str | None = None  # RoboTHOR-format episodes; None: procedural scenes generated on the fly
    split: str = "train"
    scenes: tuple[str, ...] = ()
    targets: tuple[str, ...] = ()
    difficulties: tuple[str, ...] = ()
    procedural_scenes: int = 8  # on the fly: this many scenes of the split's family
    episodes_per_scene: int = 24
    order: str = "random"  # "random" (seeded) | "sequential"
    seed: int = 0
    width: int = 224
    height: int = 224
    depth: bool = False
    n_actions: int = 6  # 6, or 4 (no look actions, horizon fixed at 0)
    max_steps: int = MAX_STEPS
    reward: rewards.RewardConfig = field(default_factory=rewards.RewardConfig)
    agent_type: str = "stochastic"  # "stochastic" (noisy moves and turns, the LoCoBot's) | "deterministic"
    visibility_distance: float = 1.0
    field_of_view: float = CHALLENGE_FOV
    rotate_step_degrees: float = 30.0

    def __post_init__(self) -> None:
        check(self.sim in ("embedded", "thor"), "sim", f"must be 'embedded' or 'thor', got {self.sim!r}")
        check(self.split in SPLITS, "split", f"must be one of {', '.join(SPLITS)}, got {self.split!r}")
        check(self.n_actions in (4, 6), "n_actions", f"must be 6 or 4, got {self.n_actions!r}")
        check(self.order in ("random", "sequential"), "order", f"must be 'random' or 'sequential', got {self.order!r}")
        check(self.agent_type in ("stochastic", "deterministic"), "agent_type",
              f"must be 'stochastic' or 'deterministic', got {self.agent_type!r}")
        for name, lo, hi in (("width", 16, 2048), ("height", 16, 2048), ("max_steps", 1, 100_000),
                             ("procedural_scenes", 1, 10_000), ("episodes_per_scene", 1, 100_000)):
            value = getattr(self, name)
            check(lo <= value <= hi, name, f"must be from {lo} to {hi}, got {value!r}")
        check(0 <= self.seed < 2**63, "seed", f"must be a whole number from 0, got {self.seed!r}")
        check(0.0 < self.visibility_distance <= 100.0, "visibility_distance",
              f"must be in (0, 100] metres, got {self.visibility_distance!r}")
        check(0.0 < self.field_of_view < 180.0, "field_of_view", f"must be in (0, 180) degrees, got {self.field_of_view!r}")
        check(0.0 < self.rotate_step_degrees <= 180.0, "rotate_step_degrees",
              f"must be in (0, 180] degrees, got {self.rotate_step_degrees!r}")
        if isinstance(self.reward, str):
            object.__setattr__(self, "reward", rewards.reward_config(self.reward))
        for name in ("scenes", "targets", "difficulties"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        bad = sorted(set(self.targets) - set(TARGET_TYPES))
        check(not bad, "targets", f"unknown target type(s) {bad}; known: {', '.join(TARGET_TYPES)}")
        bad = sorted(set(self.difficulties) - set(DIFFICULTIES))
        check(not bad, "difficulties", f"unknown difficulty {bad}; known: {', '.join(DIFFICULTIES)}")

    @property
    def action_names(self) -> tuple[str, ...]:
        return ACTIONS_6 if self.n_actions == 6 else ACTIONS_4

    def controller_kwargs(self) -> dict:
        """The challenge's `initialize` keys, plus frame size."""
        return dict(width=self.width, height=self.height, gridSize=0.25, rotateStepDegrees=self.rotate_step_degrees,
                    visibilityDistance=self.visibility_distance, fieldOfView=self.field_of_view,
                    agentMode="locobot", agentType=self.agent_type, continuousMode=True, snapToGrid=False,
                    renderDepthImage=self.depth)


def env_config(**values) -> EnvConfig:
    """An EnvConfig from plain values (YAML, JSON, keyword arguments); `reward` may be a name or a mapping."""
    return from_dict(EnvConfig, values)


def config_dict(config: EnvConfig) -> dict:
    """The config as plain JSON-able values (`env_config(**d)` rebuilds it)."""
    return to_dict(config)
