"""`TrainConfig`: one typed tree per run, holding the env's config (with its reward), the model's,
PPO's and the replay source's; loaded from YAML, overridden from the command line (`--set
KEY=VALUE` reaches every field, `reward.r_expl` included), printed in full at the start and
saved with the run (`config.yaml`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

from objnav_data.env import EnvConfig
from objnav_data.env.config import SPLITS
from objnav_data.env.vector import MODES as VECTOR_MODES
from objnav_data.recording.options import WRITERS
from objnav_data.ray_cluster import BACKENDS
from objnav_data.typed_config import check, config_of, from_dict, load_yaml, read_yaml, save_yaml, to_dict

from .models import UNNAMED_PRECISION, ModelConfig, model_config, resolve_precision
from .ppo import PPOConfig

SOURCES = ("live", "replay")
OBJECTIVES = ("ppo", "bc")


@dataclass(frozen=True)
class ReplayConfig:
    """Training from recordings (`--source replay DIR...`)."""

    recordings: tuple[str, ...] = ()  # recording directories
    objective: str = "ppo"  # ppo (recorded log-probs and values) | bc (behaviour cloning)
    inflection_weighting: bool = False  # bc: weight N/n_I where the action changes
    batch: int = 1024  # recorded steps per update (whole episodes, at least this many)
    prefetch: int = 16  # episodes decoded ahead of the learner
    features: bool = False  # train on stored encoder features (objnav-train features DIR --model M)

    def __post_init__(self) -> None:
        check(self.objective in OBJECTIVES, "objective", f"must be ppo or bc, got {self.objective!r}")
        check(self.batch >= 1, "batch", f"must be at least 1, got {self.batch!r}")
        check(self.prefetch >= 1, "prefetch", f"must be at least 1, got {self.prefetch!r}")


@dataclass(frozen=True)
class TrainConfig:
    """A training run. `env.seed` is the run's `seed`, and `env.depth` follows the model. The
    defaults are the CPU default (`configs/cnn-cpu.yaml`): the `cnn` (cpu encoder, GRU 128) at
    64x64, 32 envs in this process x 32 steps per update, PPO's 4 epochs in 2 minibatches of 16
    sequences of 32 steps; the study's settings are in `configs/rgb*-resnet18-*.yaml`."""

    out: str = "runs/objnav"
    source: str = "live"  # live | replay (train from recordings)
    steps: int = 200_000  # environment steps in all (the study's budgets: 10M, 20M, 50M)
    budget: str = ""  # a name for the budget, e.g. "study-50M"
    workers: int = 32  # environments (the study: 32)
    rollout: int = 32  # steps per environment per update (the study: 256)
    vector: str = "in_process"  # in_process: all envs in the learner's process | processes: one each
    backend: str = "local"  # local (this machine) | ray (env workers as actors across a Ray cluster)
    ray_address: str = ""  # the Ray cluster to join (`ray start --head` prints it); empty: start one here
    seed: int = 0
    threads: int = 2  # torch threads in the learner (the env workers idle while it learns)
    checkpoint_every: int = 10  # updates
    val_every: int = 0  # updates between validations (0: only at the end)
    val_episodes: int = 48
    val_split: str = "val"
    record: str | None = None  # write every rollout step to this recording directory
    record_writer: str = "process"  # where --record's files are made: process | thread | inline (README)
    init: str | None = None  # start from this checkpoint's (or run directory's) agent weights
    init_encoder: str | None = None  # take only the encoder's weights from this checkpoint (or run directory)
    env: EnvConfig = field(default_factory=lambda: EnvConfig(width=64, height=64))
    # the CPU default: the cnn in bf16 where the CPU has it (a config naming the cnn inherits this too)
    model: ModelConfig = field(default_factory=lambda: model_config(precision="auto"))
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(num_minibatches=2, seq_len=32))  # CPU-sized
    replay: ReplayConfig = field(default_factory=ReplayConfig)

    ALIASES: ClassVar[dict[str, str]] = {"reward": "env.reward"}

    def __post_init__(self) -> None:
        check(self.source in SOURCES, "source", f"must be live or replay, got {self.source!r}")
        check(1 <= self.steps <= 10**12, "steps", f"must be from 1 to 10**12, got {self.steps!r}")
        check(1 <= self.workers <= 1024, "workers", f"must be from 1 to 1024, got {self.workers!r}")
        check(self.rollout >= 1, "rollout", f"must be at least 1, got {self.rollout!r}")
        check(self.vector in VECTOR_MODES, "vector", f"must be one of {', '.join(VECTOR_MODES)}, got {self.vector!r}")
        check(self.backend in BACKENDS, "backend", f"must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        check(self.backend == "local" or self.source == "live", "backend",
              "ray runs env workers: it is for --source live (replay reads recordings on the learner)")
        check(0 <= self.seed < 2**31, "seed", f"must be from 0 to 2**31 - 1, got {self.seed!r}")
        check(1 <= self.threads <= 256, "threads", f"must be from 1 to 256, got {self.threads!r}")
        check(self.checkpoint_every >= 1, "checkpoint_every", f"must be at least 1, got {self.checkpoint_every!r}")
        check(self.val_every >= 0, "val_every", f"must be 0 (only at the end) or more, got {self.val_every!r}")
        check(self.val_episodes >= 1, "val_episodes", f"must be at least 1, got {self.val_episodes!r}")
        check(self.record_writer in WRITERS, "record_writer",
              f"must be one of {', '.join(WRITERS)}, got {self.record_writer!r}")
        check(self.val_split in SPLITS, "val_split", f"must be one of {', '.join(SPLITS)}, got {self.val_split!r}")
        seq = self.ppo.seq_len
        check(self.source == "replay" or not seq or seq >= self.rollout or self.rollout % seq == 0, "ppo.seq_len",
              f"must divide rollout ({self.rollout}) (or be 0 or at least the rollout: whole rollouts), got {seq}")
        if self.source == "replay":
            check(bool(self.replay.recordings), "replay.recordings",
                  "--source replay needs recording directories: objnav-train --source replay DIR [DIR...]")
        else:
            check(not self.replay.recordings, "replay.recordings",
                  f"recordings {list(self.replay.recordings)} given with --source live; add --source replay to "
                  "train from them")
        check(self.env.seed in (0, self.seed), "env.seed", f"is the run's seed ({self.seed}); set seed instead")
        depth = self.model.name == "rgbd-resnet18"
        check(depth or not self.env.depth, "env.depth", f"the {self.model.name} model takes no depth frames; "
                                                        "use model rgbd-resnet18")
        object.__setattr__(self, "env", replace(self.env, seed=self.seed, depth=depth))

    @property
    def batch(self) -> int:
        return self.workers * self.rollout

    @property
    def n_updates(self) -> int:
        return max(1, self.steps // (self.replay.batch if self.source == "replay" else self.batch))

    def val_env(self, split: str | None = None) -> EnvConfig:
        """The env of validation and evaluation: episodes in order, the same frames and rewards."""
        return replace(self.env, split=split or self.val_split, order="sequential")


def config_to_dict(cfg: TrainConfig) -> dict:
    return to_dict(cfg)


def config_from_dict(values: dict) -> TrainConfig:
    return from_dict(TrainConfig, values)


def load_config(path: str | Path) -> TrainConfig:
    return load_yaml(TrainConfig, path)


def load_run_config(path: str | Path) -> TrainConfig:
    """A run's saved config.yaml. One saved before `model.precision` existed names none, and its run
    trained in float32, which the CPU default's auto would not give it back where bf16 is native."""
    saved = read_yaml(path)
    cfg = config_of(TrainConfig, saved, path)
    if not isinstance(saved.get("model"), dict) or "precision" not in saved["model"]:
        cfg = replace(cfg, model=replace(cfg.model, precision=UNNAMED_PRECISION))
    return cfg


def with_precision_resolved(cfg: TrainConfig) -> TrainConfig:
    """`cfg` with `model.precision` auto made float32 or bfloat16 for this CPU: what a run saves and runs."""
    return replace(cfg, model=replace(cfg.model, precision=resolve_precision(cfg.model.precision)))


def save_config(cfg: TrainConfig, path: str | Path) -> None:
    save_yaml(cfg, path)
