"""`TrainConfig`: one typed dataclass per run, loadable from YAML, overridden from the command line,
printed in full at the start and saved with the run (`config.yaml`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import yaml

from objnav_data.errors import ObjnavError

from objnav_train.ppo import PPOConfig


@dataclass(frozen=True)
class TrainConfig:
    out: str = "runs/objnav"
    source: str = "live"  # live | replay (train from recordings)
    sim: str = "embedded"  # embedded | thor
    model: str = "cnn"  # rgb-resnet18 | rgbd-resnet18 | cnn
    encoder_weights: str = "imagenet"  # imagenet (local cache) | PATH | random
    reward: str = "sparse"
    steps: int = 200_000  # environment steps in all (the study's budgets: 10M, 20M, 50M)
    budget: str = ""  # a name for the budget, e.g. "study-50M"
    workers: int = 2
    rollout: int = 128  # steps per worker per update (the study: 256 x 32 workers)
    seed: int = 0
    threads: int = 2  # torch threads in the learner (the env workers idle while it learns)
    checkpoint_every: int = 10  # updates
    val_every: int = 0  # updates between validations (0: only at the end)
    val_episodes: int = 48
    record: str | None = None  # write every rollout step to this recording directory
    # environment
    dataset_dir: str | None = None  # RoboTHOR-format episodes; None: procedural scenes on the fly
    split: str = "train"
    val_split: str = "val"
    procedural_scenes: int = 8
    episodes_per_scene: int = 24
    difficulties: tuple[str, ...] = ()
    width: int = 64
    height: int = 64
    n_actions: int = 6
    max_steps: int = 500
    initial_stop_prob: float = 0.0  # Stop's probability under the initial policy; 0: all actions equally likely
    init: str | None = None  # start from this checkpoint's (or run directory's) agent weights
    init_encoder: str | None = None  # take only the encoder's weights from this checkpoint (or run directory)
    freeze_encoder: bool = False  # cnn: keep the encoder fixed, as the ResNet18 models keep theirs
    # replay (--source replay)
    replay: tuple[str, ...] = ()  # recording directories
    objective: str = "ppo"  # ppo (recorded log-probs and values) | bc (behaviour cloning)
    inflection_weighting: bool = False  # bc: weight N/n_I where the action changes
    replay_batch: int = 1024  # recorded steps per update (whole episodes, at least this many)
    replay_prefetch: int = 16  # episodes decoded ahead of the learner
    features: bool = False  # train on stored encoder features (objnav-data features DIR --model M)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        if self.source not in ("live", "replay"):
            raise ObjnavError(f"--source must be live or replay, got {self.source!r}")
        if self.workers < 1 or self.rollout < 1 or self.steps < 1:
            raise ObjnavError("--workers, --rollout and --steps must be at least 1")
        if self.objective not in ("ppo", "bc"):
            raise ObjnavError(f"--objective must be ppo or bc, got {self.objective!r}")
        if self.replay_batch < 1:
            raise ObjnavError("--replay-batch must be at least 1")
        object.__setattr__(self, "difficulties", tuple(self.difficulties))
        object.__setattr__(self, "replay", tuple(self.replay))

    @property
    def batch(self) -> int:
        return self.workers * self.rollout

    @property
    def n_updates(self) -> int:
        return max(1, self.steps // (self.replay_batch if self.source == "replay" else self.batch))


def config_to_dict(cfg: TrainConfig) -> dict:
    d = asdict(cfg)
    d["difficulties"] = list(cfg.difficulties)
    d["replay"] = list(cfg.replay)
    return d


def config_from_dict(values: dict) -> TrainConfig:
    known = {f.name for f in fields(TrainConfig)}
    unknown = set(values) - known
    if unknown:
        raise ObjnavError(f"unknown config key(s) {sorted(unknown)}; known: {sorted(known)}")
    values = dict(values)
    ppo = values.pop("ppo", None) or {}
    known_ppo = {f.name for f in fields(PPOConfig)}
    bad = set(ppo) - known_ppo
    if bad:
        raise ObjnavError(f"unknown ppo key(s) {sorted(bad)}; known: {sorted(known_ppo)}")
    return TrainConfig(**values, ppo=PPOConfig(**ppo))


def load_config(path: str | Path) -> TrainConfig:
    path = Path(path)
    if not path.is_file():
        raise ObjnavError(f"{path}: no such config file")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ObjnavError(f"{path}: a config is a YAML mapping of keys to values")
    return config_from_dict(data)


def save_config(cfg: TrainConfig, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))


def with_overrides(cfg: TrainConfig, **overrides) -> TrainConfig:
    """Command-line values that were given (not None) replace the config's."""
    given = {k: v for k, v in overrides.items() if v is not None}
    ppo = {k[4:]: given.pop(k) for k in list(given) if k.startswith("ppo_")}
    cfg = replace(cfg, **given)
    return replace(cfg, ppo=replace(cfg.ppo, **ppo)) if ppo else cfg


def with_settings(cfg: TrainConfig, settings: list[str]) -> TrainConfig:
    """`--set KEY=VALUE` overrides for any config field (`ppo.KEY` for PPO's); VALUE is YAML."""
    data = config_to_dict(cfg)
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ObjnavError(f"--set {item!r}: expected KEY=VALUE, e.g. --set ppo.entropy_coef=0.02")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ObjnavError(f"--set {item!r}: {text!r} is not a YAML value") from None
        *parents, name = key.split(".")
        node = data
        for part in parents:
            if not isinstance(node.get(part), dict):
                raise ObjnavError(f"--set {item!r}: {part!r} is not a config section (known: ppo)")
            node = node[part]
        if name not in node:
            raise ObjnavError(f"--set {item!r}: unknown key {key!r}; known: {', '.join(sorted(node))}")
        node[name] = _typed(item, key, node[name], value)
    return config_from_dict(data)


def _typed(item: str, key: str, old, value):
    """`value` as the type of the field's current value `old`, or a clear error."""
    if isinstance(old, float) and isinstance(value, str):  # YAML 1.1 reads 1e-4 as a string
        try:
            value = float(value)
        except ValueError:
            pass
    if old is None or value is None:
        return value
    if isinstance(old, bool):
        valid = isinstance(value, bool)
    elif isinstance(old, (int, float)):
        valid = isinstance(value, (int, float)) and not isinstance(value, bool) \
            and (isinstance(old, float) or isinstance(value, int))
    elif isinstance(old, (list, tuple)):
        valid = isinstance(value, list)
    else:
        valid = isinstance(value, type(old))
    if not valid:
        raise ObjnavError(f"--set {item!r}: {key} takes a {type(old).__name__}, got {value!r}")
    return float(value) if isinstance(old, float) else value
