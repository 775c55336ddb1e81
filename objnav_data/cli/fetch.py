"""`objnav-data fetch robothor-2021 --dest DIR`: download and verify the challenge episodes."""

from __future__ import annotations

import argparse
from pathlib import Path

from objnav_data.dataset.fetch import DATASETS, ROBOTHOR_BASE_URL, fetch


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fetch", help="download a dataset, checking every file's sha256")
    p.add_argument("name", choices=DATASETS)
    p.add_argument("--dest", type=Path, default=Path("data/robothor-2021"), help="default: data/robothor-2021")
    p.add_argument("--base-url", default=ROBOTHOR_BASE_URL, help="mirror holding SPLIT/episodes/*.json.gz")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds per request (default 10)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    fetch(args.name, args.dest, base_url=args.base_url, timeout=args.timeout)
    return 0
