"""Download the RoboTHOR 2021 challenge episodes, checked against a shipped sha256 list.

Every file is written to `NAME.part`, checked, then renamed, so an interrupted fetch leaves
no half file under the real name; the next run skips verified files and resumes a `.part`
with an HTTP range request.
"""

from __future__ import annotations

import hashlib
import os
import urllib.error
import urllib.request
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from objnav_data.errors import FetchError

ROBOTHOR_COMMIT = "f3c4f35bc397aff4d5236e269efe3ff41f6d218e"
ROBOTHOR_BASE_URL = f"https://raw.githubusercontent.com/allenai/robothor-challenge/{ROBOTHOR_COMMIT}/dataset"
DATASETS = ("robothor-2021",)
_CHUNK = 1 << 16


@dataclass(frozen=True)
class ManifestEntry:
    sha256: str
    path: str  # relative to the dataset directory, e.g. "val/episodes/FloorPlan_Val1_1.json.gz"


def manifest(name: str = "robothor-2021") -> list[ManifestEntry]:
    """The shipped checksum list of a dataset."""
    if name not in DATASETS:
        raise FetchError(f"unknown dataset {name!r}; known: {', '.join(DATASETS)}")
    text = resources.files("objnav_data").joinpath(f"dataset/manifests/{name}.sha256").read_text()
    entries = []
    for line in text.splitlines():
        if line.strip() and not line.startswith("#"):
            digest, path = line.split(maxsplit=1)
            entries.append(ManifestEntry(digest, path.strip()))
    return entries


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def _no_network(url: str, dest: Path, exc: Exception) -> FetchError:
    return FetchError(
        f"cannot download {url} ({exc}); without network, copy the folders train/ val/ test/ debug/ "
        f"from dataset/ of github.com/allenai/robothor-challenge at commit {ROBOTHOR_COMMIT} into {dest} by hand "
        f"(layout SPLIT/episodes/*.json.gz), then run this command again to verify them"
    )


def _download(url: str, part: Path, timeout: float) -> None:
    """Append the rest of `url` to `part`, resuming from its current size."""
    have = part.stat().st_size if part.exists() else 0
    request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
    with urllib.request.urlopen(request, timeout=timeout) as response:
        mode = "ab" if have and response.status == 206 else "wb"
        with open(part, mode) as f:
            while block := response.read(_CHUNK):
                f.write(block)


def fetch(name: str, dest: str | Path, base_url: str = ROBOTHOR_BASE_URL, timeout: float = 10.0,
          log=print) -> int:
    """Fetch every file of the manifest into `dest`; return how many were downloaded."""
    dest = Path(dest)
    entries = manifest(name)
    downloaded = 0
    for i, entry in enumerate(entries, 1):
        target = dest / entry.path
        if target.exists() and sha256_of(target) == entry.sha256:
            continue
        made = [d for d in (target.parent, *target.parent.parents) if not d.exists()]
        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(target.name + ".part")
        url = f"{base_url.rstrip('/')}/{entry.path}"
        for attempt in range(2):
            try:
                _download(url, part, timeout)
            except (urllib.error.URLError, OSError) as exc:
                for d in made:  # the folders made for this file, when it got nothing (a .part stays, to resume)
                    if d.is_dir() and not any(d.iterdir()):
                        d.rmdir()
                raise _no_network(url, dest, exc) from None
            if sha256_of(part) == entry.sha256:
                break
            part.unlink()  # a bad resume or a changed file: start this one over once
        else:
            raise FetchError(f"{url}: sha256 does not match the shipped list after two tries; not saved")
        os.replace(part, target)
        downloaded += 1
        log(f"[{i}/{len(entries)}] {entry.path}")
    log(f"{name}: {len(entries)} files verified in {dest} ({downloaded} downloaded)")
    return downloaded


def verify(name: str, dest: str | Path) -> list[str]:
    """Paths of the manifest that are missing or differ in `dest`."""
    dest = Path(dest)
    return [e.path for e in manifest(name) if not (dest / e.path).exists() or sha256_of(dest / e.path) != e.sha256]

