"""`objnav-data sim-check DATASET_DIR`: the embedded RoboTHOR approximation against the dataset.

For each train and val scene: starts reachable, and two shares of episodes within 15% of
`shortest_path_length`: the planner's geodesic from the start to the end of the dataset's path (the
floor's fit), and the length of `GetShortestPath(objectType)` from the start (the object's fit: the
call the dataset was made with). Acceptance for both: >= 95% over a split, >= 90% in every val scene.
And the share of episodes whose target can be seen from the floor at all (the others no agent can
succeed on: the ceiling of success).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from objnav_data.dataset.episodes import split_files
from objnav_data.errors import ObjnavError
from objnav_data.sim.robothor_check import check_scene


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim-check", help="check the embedded RoboTHOR scenes against the dataset's paths, "
                                         "and that every target can be seen")
    p.add_argument("dataset_dir", type=Path, help="the RoboTHOR 2021 episodes (SPLIT/episodes/*.json.gz)")
    p.add_argument("--splits", nargs="+", default=["train", "val"], help="the splits whose episodes are checked "
                   "(default: train val; test has no paths)")
    p.add_argument("--scenes", nargs="+", help="only these scenes")
    p.add_argument("--tolerance", type=float, default=0.15, help="a geodesic within this fraction of the "
                   "dataset's path length counts as agreeing (default 0.15)")
    p.add_argument("--json", action="store_true", help="one JSON object at the end instead of the table")
    p.set_defaults(run=run)


def _measure(rows: list, n: int, count: str, prefix: str) -> dict:
    """One fit measure over a split: its share, and the worst scene with its share."""
    share = [getattr(r, count) / r.episodes for r in rows]
    worst = min(range(len(rows)), key=share.__getitem__) if rows else None
    return {f"{prefix}fraction_within": sum(getattr(r, count) for r in rows) / max(n, 1),
            f"{prefix}worst_scene": rows[worst].scene if rows else None,
            f"{prefix}worst_scene_fraction": share[worst] if rows else 0.0}


def run(args: argparse.Namespace) -> int:
    if not (0 < args.tolerance < 10):  # also refuses nan
        raise ObjnavError(f"--tolerance {args.tolerance}: must be a fraction above 0 (0.15 is 15%)")
    results = {}
    t0 = time.perf_counter()
    per_split = {split: [p.name[: -len(".json.gz")] for p in split_files(args.dataset_dir, split)]
                 for split in args.splits}
    if args.scenes:
        known = {n for names in per_split.values() for n in names}
        unknown = sorted(set(args.scenes) - known)
        if unknown:
            raise ObjnavError(f"--scenes: {', '.join(unknown)} not in {args.dataset_dir} "
                              f"({', '.join(args.splits)}); e.g. {', '.join(sorted(known)[:3])}")
    for split, names in per_split.items():
        if args.scenes:
            names = [n for n in names if n in args.scenes]
        rows = []
        for k, name in enumerate(names, 1):
            r = check_scene(name, args.dataset_dir, (split,), args.tolerance)
            rows.append(r)
            if not args.json:
                print(f"[{split} {k}/{len(names)}] {name:<22} episodes {r.episodes:>5}  starts reachable "
                      f"{r.starts_reachable:>5}  within {args.tolerance:.0%}: to path end {r.fraction_within:6.1%} "
                      f"(median {r.median_ratio:.3f}), GetShortestPath {r.path_fraction_within:6.1%} "
                      f"(median {r.path_median_ratio:.3f}), target in view {r.in_view / r.episodes:6.1%}  "
                      f"({time.perf_counter() - t0:.0f} s)")
        n, in_view = sum(r.episodes for r in rows), sum(r.in_view for r in rows)
        results[split] = {"scenes": len(rows), "episodes": n, "starts_reachable": sum(r.starts_reachable for r in rows),
                          **_measure(rows, n, "within", ""), **_measure(rows, n, "path_within", "path_"),
                          "in_view": in_view, "in_view_fraction": in_view / max(n, 1)}
    if args.json:
        print(json.dumps(results))
    else:
        for split, r in results.items():
            print(f"{split}: {r['scenes']} scenes, {r['episodes']} episodes, starts reachable "
                  f"{r['starts_reachable']}/{r['episodes']}; within tolerance: start to path end "
                  f"{r['fraction_within']:.2%} (worst scene {r['worst_scene']} {r['worst_scene_fraction']:.1%}), "
                  f"GetShortestPath(objectType) {r['path_fraction_within']:.2%} (worst scene "
                  f"{r['path_worst_scene']} {r['path_worst_scene_fraction']:.1%}); target in view from the floor "
                  f"{r['in_view']}/{r['episodes']} ({r['in_view_fraction']:.2%})")
    return 0
