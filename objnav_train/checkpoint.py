"""Checkpoints: where they are, writing them atomically, and starting weights from other runs.

A checkpoint is one torch file of plain parts: the config, the agent (weights and what rebuilds
it), the optimizer, counters, the torch and numpy generators, RND and its statistics, and the
sampler's state (live: pending observations, GRU state, every env worker's state; replay: the
stream position), so `--resume` continues bit for bit.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from objnav_data.errors import ObjnavError

from .models import ObjectNavAgent


def checkpoint_path(target: str | Path) -> Path:
    """A .pt file as given, or a run directory's best checkpoint (else its latest)."""
    p = Path(target)
    if p.is_dir():
        ckpts = p / "checkpoints"
        p = ckpts / "best.pt" if (ckpts / "best.pt").exists() else ckpts / "latest.pt"
    return p


def save(path: Path, state: dict) -> Path:
    """Write `state` to `path` atomically (a kill leaves the previous checkpoint whole)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def load(path: Path, flag: str) -> dict:
    """A checkpoint's dict, or one line naming `flag` and the file when it is not one."""
    if not path.is_file():
        raise ObjnavError(f"{flag} {path}: no checkpoint there (a .pt file or a run directory)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a cut, foreign or corrupt file: torch raises many kinds
        raise ObjnavError(f"{flag} {path}: not a readable checkpoint ({type(exc).__name__}); "
                          "point at a run directory or a checkpoints/*.pt file") from None
    if not isinstance(state, dict) or "agent" not in state:
        raise ObjnavError(f"{flag} {path}: not an objnav checkpoint (no agent weights)")
    return state


def init_from(agent: ObjectNavAgent, target: str, encoder_only: bool = False) -> None:
    """Load another run's agent weights (a checkpoint file or run directory), or only its encoder's."""
    flag = "--init-encoder" if encoder_only else "--init"
    state, module = load(checkpoint_path(target), flag)["agent"], agent
    if encoder_only:
        state = {k.removeprefix("encoder."): v for k, v in state.items() if k.startswith("encoder.")}
        module = agent.encoder
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        raise ObjnavError(f"{flag} {target}: its {'encoder' if encoder_only else 'agent'} does not fit this "
                          f"run's model {agent.cfg.name!r} ({str(exc).splitlines()[0]})") from None


def load_agent(target: str | Path):
    """(agent, its run's config, the checkpoint file) of a run directory or a .pt file."""
    from .config import config_from_dict
    from .models import agent_from_meta

    path = checkpoint_path(target)
    if not path.exists():
        raise ObjnavError(f"{target}: no checkpoint (checkpoints/best.pt or latest.pt)")
    state = load(path, "eval")
    agent = agent_from_meta(state["model"])  # the weights come from the checkpoint
    agent.load_state_dict(state["agent"])
    return agent, config_from_dict(state["config"]), path
