"""`ReplaySampler`: recorded episodes as learner `Batch`es (`--source replay DIR...`).

Each update takes whole episodes (at least `replay.batch` steps) from a stream that visits the
episodes in a fresh seeded permutation every pass, decoded ahead by a reader thread, packed
first-fit into columns. The run's env (frame size, scenes, reward, step limit) comes from what
the recordings were made with, so validation and `eval` use the same setup.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from objnav_data.env.config import config_dict, env_config
from objnav_data.env.policies import POLICIES
from objnav_data.errors import ObjnavError
from objnav_data.typed_config import to_dict

from .batch import Batch
from .bc import inflection_coefficient
from .config import TrainConfig
from .models import ObjectNavAgent
from .replay import ReplayFiles, ReplayStream, features_dir, load_sequence, pack

# what a run takes over from the recordings' env config; split, filters, seed, order and depth stay the run's
RECORDED_ENV_FIELDS = ("sim", "procedural_scenes", "episodes_per_scene", "width", "height", "n_actions", "max_steps",
                       "reward", "difficulties", "agent_type", "visibility_distance", "field_of_view",
                       "rotate_step_degrees")


def replay_config(cfg: TrainConfig, data: ReplayFiles, explicit: tuple[str, ...] = ()) -> TrainConfig:
    """The run's env fields (for validation and eval) from what the recordings were made with.

    `explicit`: the dotted keys the user set (flags, `--set`); one the recordings decide otherwise
    is refused, as taking the recorded value would drop it without a word."""
    recorded = data.env_config
    if not recorded:
        return cfg
    asked = to_dict(cfg.env)
    for key in explicit:
        path = key.split(".")[1:] if key.startswith("env.") else []
        if not path or path[0] not in RECORDED_ENV_FIELDS or path[0] not in recorded:
            continue
        was, now = recorded, asked
        for part in path:
            was = was.get(part) if isinstance(was, dict) else None
            now = now.get(part) if isinstance(now, dict) else None
        if was is not None and was != now:
            raise ObjnavError(f"{key} {now!r}: the recordings were made with {was!r}, and replay takes {path[0]} from "
                              "them (validation and eval run as they were recorded); leave it out")
    values = {k: recorded[k] for k in RECORDED_ENV_FIELDS if k in recorded}
    if cfg.env.dataset_dir is None and recorded.get("dataset_dir"):
        if not Path(recorded["dataset_dir"]).exists():
            raise ObjnavError(f"the recordings were made on {recorded['dataset_dir']}, which is not here; pass "
                              "--dataset-dir DIR for validation")
        values["dataset_dir"] = recorded["dataset_dir"]
    return replace(cfg, env=env_config(**{**config_dict(cfg.env), **values}))


def check_replay(cfg: TrainConfig, data: ReplayFiles, agent: ObjectNavAgent) -> None:
    """Refuse what cannot be replayed before any work: PPO on scripted policies' episodes or on
    prediction-error bonuses, features of a trained encoder or stale ones."""
    if cfg.replay.features and cfg.model.name == "cnn":
        raise ObjnavError("--features: the cnn encoder is trained, so its features cannot be stored; "
                          "use rgb-resnet18 or rgbd-resnet18")
    scripted = sorted(set(data.policies) & set(POLICIES))  # these never record log-probs and values
    if cfg.replay.objective == "ppo" and scripted:
        raise ObjnavError(f"--objective ppo: the recordings hold episodes of the {', '.join(scripted)} policy, "
                          "with no recorded log-probs and values; PPO from replay needs recordings made by "
                          "objnav-train --record or objnav-train eval --record, or use --objective bc")
    if cfg.replay.objective == "ppo" and cfg.env.reward.intrinsic:
        raise ObjnavError(f"--objective ppo on {cfg.env.reward.scheme} recordings: prediction-error bonuses come "
                          "from the live predictor and cannot be replayed; use --objective bc or a count-based scheme")
    if not cfg.replay.features:
        return
    from .features import encoder_digest, read_features_meta

    model = cfg.model
    digest = encoder_digest(agent)
    for d in cfg.replay.recordings:
        meta = read_features_meta(features_dir(Path(d), model.name))
        if meta["encoder_sha256"] != digest:
            raise ObjnavError(f"{d}: features were computed with encoder weights {meta['encoder_weights']!r} "
                              f"(sha256 {meta['encoder_sha256'][:12]}), not this run's ({model.encoder_weights!r}, "
                              f"{digest[:12]}); recompute with objnav-train features {d} --model {model.name} "
                              f"--encoder-weights {model.encoder_weights}")


class ReplaySampler:
    def __init__(self, cfg: TrainConfig, data: ReplayFiles, hidden: int, start: tuple[int, int] = (0, 0),
                 log=print) -> None:
        self.cfg, self.data, self.hidden = cfg, data, hidden
        load = partial(load_sequence, use_features=cfg.model.name if cfg.replay.features else None,
                       depth=cfg.model.name == "rgbd-resnet18")
        self.coefficient = None
        if cfg.replay.objective == "bc" and cfg.replay.inflection_weighting:
            self.coefficient, n, n_i = inflection_coefficient(data.files, log)
            log(f"inflection weighting: {n_i} of {n} steps are inflections, weight N/n_I = {self.coefficient:.3f}")
        self.stream = ReplayStream(data.files, load, seed=cfg.seed, start=start, prefetch=cfg.replay.prefetch,
                                   on_skip=log)

    def collect(self) -> tuple[Batch, dict]:
        """Whole episodes until `replay.batch` steps, packed; (the batch, its stats for the log)."""
        wait0 = self.stream.wait_s
        seqs = self.stream.take(self.cfg.replay.batch)
        batch = pack(seqs, self.hidden, min_len=self.cfg.ppo.seq_len or 64, inflection=self.coefficient)
        if self.cfg.replay.objective == "ppo" and (batch.logp is None or batch.values is None):
            missing = next(s.record_id for s in seqs if s.log_probs is None or s.values is None)
            raise ObjnavError(f"episode {missing} has no recorded log-probs and values (policy outputs); PPO from "
                              "replay needs recordings made by objnav-train --record or objnav-train eval --record, "
                              "or use --objective bc")
        stats = {"episodes": len(seqs), "replay_pass": self.stream.position[0],
                 "behaviour_success": float(np.mean([s.success for s in seqs])),
                 "padding_fraction": 1.0 - batch.n_steps / batch.mask.numel(),
                 "wait_s": self.stream.wait_s - wait0}  # the loop turns it into replay_wait_fraction
        return batch, stats

    def state_dict(self) -> dict:
        return {"replay_position": list(self.stream.position)}

    def close(self) -> None:
        self.stream.close()
