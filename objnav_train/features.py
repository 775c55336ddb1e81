"""Frozen-encoder features stored beside a recording, so replay training skips the ResNet.

Layout: `DIR/features/MODEL/RECORD_ID.npy` (float16, (T + 1, 512, 7, 7), one row per recorded
step, the final observation included), `RECORD_ID.depth.npy` for rgbd-resnet18's depth stream,
and `features.json` naming the model, the encoder weights and their sha256 (replay refuses
features from other weights). 512 x 7 x 7 float16 is 50,176 bytes per step and stream.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from objnav_data.errors import ObjnavError
from objnav_data.recording.reader import Recording, read_episode

from objnav_train.models import ModelConfig, make_agent

FROZEN = ("rgb-resnet18", "rgbd-resnet18")
DTYPE = np.float16


def encoder_digest(agent) -> str:
    """sha256 of the frozen encoder's parameters and buffers."""
    h = hashlib.sha256()
    for name, tensor in sorted(agent.encoder.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


def read_features_meta(folder: Path) -> dict:
    path = folder / "features.json"
    if not path.exists():
        raise ObjnavError(f"{folder}: no stored features; run objnav-train features {folder.parent.parent} "
                          f"--model {folder.name}")
    return json.loads(path.read_text())


def _save(path: Path, array: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, array)
    os.replace(tmp, path)


def compute_features(directory: str | Path, model: str = "rgb-resnet18", encoder_weights: str = "imagenet",
                     batch: int = 32, threads: int = 2, seed: int = 0, log: Callable[[str], None] = print) -> dict:
    """Features for every episode of a recording that has none yet (resumable); returns a summary."""
    if model not in FROZEN:
        raise ObjnavError(f"--model {model}: features are stored for frozen encoders only ({', '.join(FROZEN)}); "
                          "the cnn encoder is trained")
    torch.set_num_threads(threads)
    rec = Recording(directory)
    torch.manual_seed(seed)  # as the trainer does, so `--encoder-weights random` matches a run of this seed
    agent = make_agent(ModelConfig(name=model, encoder_weights=encoder_weights)).eval()
    digest = encoder_digest(agent)
    folder = rec.directory / "features" / model
    folder.mkdir(parents=True, exist_ok=True)
    meta_path = folder / "features.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old["encoder_sha256"] != digest:
            raise ObjnavError(f"{folder}: holds features of other encoder weights ({old['encoder_weights']!r}); "
                              "delete the folder to recompute them with these")
    depth = model == "rgbd-resnet18"
    rows = [r for r in rec.index.to_pylist() if r["status"] == "complete"]
    frames = 0
    t0 = time.perf_counter()
    for k, row in enumerate(rows):
        out = folder / f"{row['record_id']}.npy"
        if out.exists() and (not depth or out.with_suffix(".depth.npy").exists()):
            continue
        ep = read_episode(rec.directory / row["file"])
        if depth and ep.depth is None:
            raise ObjnavError(f"{ep.path}: rgbd-resnet18 features need depth frames; record with --depth")
        streams = [("", ep.frames, agent.features)] + ([(".depth", ep.depth, agent.depth_features)] if depth else [])
        with torch.no_grad():
            for suffix, images, fn in streams:
                feats = np.concatenate([fn(torch.from_numpy(np.ascontiguousarray(images[i:i + batch]))).numpy()
                                        .astype(DTYPE) for i in range(0, len(images), batch)])
                _save(folder / f"{row['record_id']}{suffix}.npy", feats)
        frames += len(ep.frames)
        rate = frames / max(time.perf_counter() - t0, 1e-9)
        log(f"features: episode {k + 1}/{len(rows)}  {frames} frames  {rate:,.1f} frames/s")
    per_step = 512 * 7 * 7 * np.dtype(DTYPE).itemsize * (2 if depth else 1)
    meta = {"model": model, "encoder_weights": encoder_weights, "encoder_sha256": digest, "dtype": "float16",
            "shape_per_step": [512, 7, 7], "streams": ["rgb", "depth"] if depth else ["rgb"],
            "bytes_per_step": per_step, "episodes": len(rows)}
    meta_path.write_text(json.dumps(meta, indent=2))
    frame_bytes = sum(r["bytes"] for r in rows) / max(sum(r["steps"] + 1 for r in rows), 1)
    return {"folder": folder, "computed_frames": frames, "episodes": len(rows), "bytes_per_step": per_step,
            "recording_bytes_per_step": frame_bytes}
