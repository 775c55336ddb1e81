"""RoboTHOR challenge episodes: load `SPLIT/episodes/*.json.gz`, validate, turn into Arrow.

The format (spec section 2) is a gzipped JSON list of episodes per scene. Loading validates
every field and raises `DatasetError` with the file, the episode index and the field, so no
half-loaded split is ever returned.
"""

from __future__ import annotations

import gzip
import json
from itertools import chain
import math
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson
import pyarrow as pa
import pyarrow.parquet as pq

from objnav_data.errors import DatasetError
from objnav_data.dataset.task import SPLITS_WITHOUT_PATHS, TARGET_TYPES

_TARGETS = frozenset(TARGET_TYPES)
_SHARED_COPY = Path(__file__).resolve().parents[2].parent / "shared" / "robothor-2021" / "dataset"
_FETCHED_COPY = Path(__file__).resolve().parents[2] / "data" / "robothor-2021"


@dataclass(frozen=True, slots=True)
class Episode:
    """One ObjectNav episode as the challenge defines it. Paths are None in the test split."""

    id: str
    scene: str
    object_type: str
    initial_position: tuple[float, float, float]
    initial_orientation: float
    initial_horizon: float
    shortest_path: tuple[tuple[float, float, float], ...] | None
    shortest_path_length: float | None
    split: str


def default_dataset_dir() -> Path | None:
    """Where the RoboTHOR 2021 episodes are: $OBJNAV_ROBOTHOR_DIR, ../shared, or data/."""
    env = os.environ.get("OBJNAV_ROBOTHOR_DIR")
    if env:
        return Path(env)
    for candidate in (_FETCHED_COPY, _SHARED_COPY):
        if (candidate / "val" / "episodes").is_dir():
            return candidate
    return None


def split_files(dataset_dir: str | Path, split: str) -> list[Path]:
    """The episode files of one split, sorted by name; errors if there are none."""
    root = Path(dataset_dir)
    if not root.is_dir():
        raise DatasetError(
            f"{root}: dataset directory not found; fetch it with "
            f"`objnav-data fetch robothor-2021 --dest {root}` or pass the right path"
        )
    folder = root / split / "episodes"
    files = sorted(folder.glob("*.json.gz"))
    if not files:
        present = sorted(p.name for p in root.iterdir() if (p / "episodes").is_dir())
        # the folder above the dataset (the challenge's download, whose splits are under dataset/)
        below = [p for p in sorted(root.iterdir()) if (p / split / "episodes").is_dir()] if not present else []
        hint = f" ({below[0]} holds split '{split}': pass that directory)" if below else ""
        raise DatasetError(
            f"{folder}: no *.json.gz episode files for split '{split}'; "
            f"splits present: {', '.join(present) or 'none'}{hint}"
        )
    return files


def _read_json_list(path: Path) -> list:
    try:
        with gzip.open(path, "rb") as f:
            raw = f.read()
    except (OSError, EOFError, zlib.error) as exc:
        raise DatasetError(f"{path}: not a readable gzip file ({exc}); re-fetch it") from None
    try:
        data = orjson.loads(raw)
    except orjson.JSONDecodeError:
        try:  # the stdlib parser also reads NaN/Infinity, which validation then locates
            data = json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{path}: not valid JSON ({exc}); re-fetch it") from None
    if not isinstance(data, list):
        raise DatasetError(f"{path}: expected a JSON list of episodes, got {type(data).__name__}")
    return data


def _bad(path: Path, index: int, field: str, problem: str) -> DatasetError:
    return DatasetError(f"{path}: episode {index}: field '{field}': {problem}")


# plausible magnitudes (RoboTHOR's apartments span about 10 m): beyond them a value is a typo or damage,
# and taken as given it would make the simulator allocate for a scene of that size
MAX_COORDINATE = 1000.0  # metres, any position or path corner
MAX_PATH_LENGTH = 1000.0  # metres
MAX_HORIZON = 90.0  # degrees, camera pitch either way
MAX_ORIENTATION = 3600.0  # degrees, yaw (any multiple of 360 is allowed up to this)
LIMITS = {"initial_position": MAX_COORDINATE, "shortest_path": MAX_COORDINATE,
          "shortest_path_length": MAX_PATH_LENGTH, "initial_horizon": MAX_HORIZON,
          "initial_orientation": MAX_ORIENTATION}


def _number(path: Path, index: int, ep: dict, field: str, value: object) -> float:
    if type(value) not in (int, float):  # bool is not a number here
        raise _bad(path, index, field, f"expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise _bad(path, index, field, f"expected a finite number, got {value}")
    limit = LIMITS.get(field)
    if limit is not None and abs(value) > limit:
        raise _bad(path, index, field, f"{value} is beyond the plausible {limit:g} in magnitude (data/README.md)")
    return float(value)


def _point(path: Path, index: int, ep: dict, field: str, value: object) -> tuple[float, float, float]:
    if not isinstance(value, dict):
        raise _bad(path, index, field, f"expected {{x, y, z}}, got {type(value).__name__}")
    try:
        return (
            _number(path, index, ep, field, value["x"]),
            _number(path, index, ep, field, value["y"]),
            _number(path, index, ep, field, value["z"]),
        )
    except KeyError as exc:
        raise _bad(path, index, field, f"missing coordinate {exc}") from None


def _field(path: Path, index: int, ep: dict, field: str) -> object:
    try:
        return ep[field]
    except KeyError:
        raise _bad(path, index, field, "missing") from None


def _string(path: Path, index: int, ep: dict, field: str) -> str:
    value = _field(path, index, ep, field)
    if not isinstance(value, str) or not value:
        raise _bad(path, index, field, f"expected a non-empty string, got {value!r}")
    return value


def parse_episode(path: Path, index: int, ep: object, split: str, require_paths: bool) -> Episode:
    """Validate one raw episode dict and return it typed."""
    if not isinstance(ep, dict):
        raise DatasetError(f"{path}: episode {index}: expected an object, got {type(ep).__name__}")
    object_type = _string(path, index, ep, "object_type")
    if object_type not in _TARGETS:
        raise _bad(
            path, index, "object_type", f"unknown target type {object_type!r}; known: {', '.join(TARGET_TYPES)}"
        )
    scene = _string(path, index, ep, "scene")
    position = _point(path, index, ep, "initial_position", _field(path, index, ep, "initial_position"))
    orientation = _number(path, index, ep, "initial_orientation", _field(path, index, ep, "initial_orientation"))
    horizon = _number(path, index, ep, "initial_horizon", _field(path, index, ep, "initial_horizon"))
    shortest_path = shortest_length = None
    if require_paths or "shortest_path_length" in ep or "shortest_path" in ep:
        shortest_length = _number(
            path, index, ep, "shortest_path_length", _field(path, index, ep, "shortest_path_length")
        )
        if shortest_length < 0:
            raise _bad(path, index, "shortest_path_length", f"negative length {shortest_length}")
        corners = _field(path, index, ep, "shortest_path")
        if not isinstance(corners, list) or not corners:
            raise _bad(path, index, "shortest_path", "expected a non-empty list of {x, y, z}")
        shortest_path = tuple(_point(path, index, ep, "shortest_path", c) for c in corners)
    return Episode(
        id=_string(path, index, ep, "id"),
        scene=scene,
        object_type=object_type,
        initial_position=position,
        initial_orientation=orientation,
        initial_horizon=horizon,
        shortest_path=shortest_path,
        shortest_path_length=shortest_length,
        split=split,
    )


def _fast_episode(ep: dict, split: str, require_paths: bool, numbers: list) -> Episode:
    """Build an Episode with only cheap checks; numbers are appended for one finite check per file.

    Anything unusual raises (KeyError, TypeError, ValueError) and the caller re-runs the
    precise `parse_episode` to report where.
    """
    p = ep["initial_position"]
    position = (p["x"], p["y"], p["z"])
    orientation, horizon = ep["initial_orientation"], ep["initial_horizon"]
    numbers.append(position)
    numbers.append((orientation, horizon))
    corners = length = None
    if require_paths or "shortest_path_length" in ep or "shortest_path" in ep:
        length = ep["shortest_path_length"]
        corners = tuple((c["x"], c["y"], c["z"]) for c in ep["shortest_path"])
        if not corners or not length >= 0:
            raise ValueError
        numbers.append((length,))
        numbers.extend(corners)
    if type(ep["id"]) is not str or type(ep["scene"]) is not str or not ep["id"] or not ep["scene"]:
        raise TypeError
    if ep["object_type"] not in _TARGETS:
        raise ValueError
    return Episode(ep["id"], ep["scene"], ep["object_type"], position, float(orientation), float(horizon),
                   corners, length if length is None else float(length), split)


def load_file(path: str | Path, split: str, require_paths: bool | None = None) -> list[Episode]:
    """Load and validate one scene file. Paths are required except in the test split."""
    path = Path(path)
    if require_paths is None:
        require_paths = split not in SPLITS_WITHOUT_PATHS
    raw = _read_json_list(path)
    numbers: list = []
    try:
        episodes = [_fast_episode(ep, split, require_paths, numbers) for ep in raw]
        flat = list(chain.from_iterable(numbers))
        values = np.abs(np.asarray(flat, dtype=np.float64))
        angles = np.array([e.initial_orientation for e in episodes] + [e.initial_horizon for e in episodes])
        n = len(episodes)
        if set(map(type, flat)) <= {int, float} and (values <= MAX_COORDINATE).all() and \
                (np.abs(angles[:n]) <= MAX_ORIENTATION).all() and (np.abs(angles[n:]) <= MAX_HORIZON).all():
            _check_file(path, episodes)
            return episodes
    except (KeyError, TypeError, ValueError, AttributeError):
        pass
    # something is off: the precise parser names the episode and the field
    episodes = [parse_episode(path, i, ep, split, require_paths) for i, ep in enumerate(raw)]
    _check_file(path, episodes)
    return episodes


def _check_file(path: Path, episodes: list[Episode]) -> None:
    """What holds across a scene file: one scene (its name's) and unique episode ids."""
    scene = path.name.removesuffix(".gz").removesuffix(".json")
    seen: set[str] = set()
    for i, e in enumerate(episodes):
        if e.scene != scene:
            raise _bad(path, i, "scene", f"{e.scene!r} in the file of scene {scene!r}; each file holds its own scene's")
        if e.id in seen:
            raise _bad(path, i, "id", f"{e.id!r} appears twice; episode ids must be unique")
        seen.add(e.id)


def load_split(dataset_dir: str | Path, split: str) -> list[Episode]:
    """Load every episode of a split, file by file in name order."""
    episodes: list[Episode] = []
    for path in split_files(dataset_dir, split):
        episodes.extend(load_file(path, split))
    return episodes


EPISODE_SCHEMA = pa.schema(
    [
        ("id", pa.string()),
        ("split", pa.string()),
        ("scene", pa.string()),
        ("object_type", pa.string()),
        ("initial_x", pa.float64()),
        ("initial_y", pa.float64()),
        ("initial_z", pa.float64()),
        ("initial_orientation", pa.float64()),
        ("initial_horizon", pa.float64()),
        ("shortest_path_length", pa.float64()),
        ("shortest_path", pa.list_(pa.struct([("x", pa.float64()), ("y", pa.float64()), ("z", pa.float64())]))),
    ]
)


def episodes_table(episodes: list[Episode]) -> pa.Table:
    """One row per episode; `shortest_path` as a list of {x, y, z} structs (null in test)."""
    starts = np.array([e.initial_position for e in episodes], dtype=np.float64).reshape(-1, 3)
    corners = [c for e in episodes if e.shortest_path is not None for c in e.shortest_path]
    xyz = np.array(corners, dtype=np.float64).reshape(-1, 3)
    counts = np.array([len(e.shortest_path) if e.shortest_path else 0 for e in episodes], dtype=np.int32)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    valid = np.array([e.shortest_path is not None for e in episodes], dtype=bool)
    points = pa.StructArray.from_arrays([pa.array(xyz[:, i]) for i in range(3)], names=["x", "y", "z"])
    paths = pa.ListArray.from_arrays(pa.array(offsets), points, mask=pa.array(~valid))
    columns = [
        pa.array([e.id for e in episodes], pa.string()),
        pa.array([e.split for e in episodes], pa.string()),
        pa.array([e.scene for e in episodes], pa.string()),
        pa.array([e.object_type for e in episodes], pa.string()),
        pa.array(starts[:, 0]),
        pa.array(starts[:, 1]),
        pa.array(starts[:, 2]),
        pa.array([e.initial_orientation for e in episodes], pa.float64()),
        pa.array([e.initial_horizon for e in episodes], pa.float64()),
        pa.array([e.shortest_path_length for e in episodes], pa.float64()),
        paths,
    ]
    return pa.Table.from_arrays(columns, schema=EPISODE_SCHEMA)


def save_parquet(table: pa.Table, path: str | Path) -> Path:
    """Write a table as Parquet atomically (temp file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
