"""`make demo`: the toolkit's main job end to end on what this machine has.

1. Dataset analysis of RoboTHOR 2021 (difficulty splits, path-length figure) when the episodes
   are found; otherwise it says how to fetch them.
2. Record expert and random episodes with the embedded simulator (MCAP + index).
3. Write them as a Rerun .rrd and as top-down PNG figures, and say how to open them.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from objnav_data.cli import lengths, splits
from objnav_data.dataset.episodes import default_dataset_dir
from objnav_data.errors import ObjnavError
from objnav_data.output_paths import output_dir
from objnav_data.typed_config import OneLineParser


def analyse_robothor(dataset_dir: Path, out: Path) -> list[Path]:
    written = []
    for split in ("train", "val", "test"):
        report = splits.analyse(dataset_dir, split)
        print(splits.format_report(report), end="\n\n")
        written += splits.write_tables(report, out / "robothor-2021")
    per_split = {s: lengths.split_lengths(dataset_dir, s) for s in ("train", "val")}
    written.append(lengths.plot_lengths(per_split, out / "robothor-2021" / "path_lengths_train_val.png"))
    return written


def record_and_view(out: Path) -> list[Path]:
    from viewers.cli import save_rrd
    from viewers.compare_rerun import check_comparable
    from viewers.overview import overview, save_overview_png
    from viewers.episode_png import save_figure

    from objnav_data.env import EnvConfig
    from objnav_data.recording import Recording, read_episode
    from objnav_data.recording.rollouts import RecordConfig, record

    written = []
    for policy, n in (("expert", 4), ("random", 4)):  # the same seed and count: the same dataset episodes
        recording = out / f"recording-{policy}"
        if (recording / "recording.json").is_file():  # the demo's own, from an earlier `make demo`: made again
            print(f"replacing the earlier demo's {recording}")
            shutil.rmtree(recording)
        config = RecordConfig(out=str(recording), policy=policy, episodes=n, seed=1,
                              env=EnvConfig(split="val", procedural_scenes=2, width=224, height=224))
        s = record(config)
        print(f"{policy}: {s['episodes']} episodes, {s['steps']} steps, success {s['success']:.2f}, "
              f"SPL {s['spl']:.2f}, {s['bytes'] / 1e6:.1f} MB")
        written.append(recording)
    expert, random = Recording(written[0]), Recording(written[1])
    files = [written[0] / f for f in expert.index.column("file").to_pylist()] + \
            [written[1] / f for f in random.index.column("file").to_pylist()]
    written.append(save_rrd(files, out / "episodes.rrd"))
    episodes = [read_episode(f, frames=False) for f in files]
    written.append(save_figure(episodes[:4], out / "trajectories_expert.png"))
    written.append(save_figure([episodes[0], episodes[4]], out / "trajectories_expert_vs_random.png"))
    pair = [files[0], files[4]]  # one dataset episode, run by both policies
    check_comparable([episodes[0], episodes[4]])
    written.append(save_rrd(pair, out / "comparison_expert_vs_random.rrd", compare=True))
    summary = overview(written[0])  # the expert recording at a glance
    written.append(save_overview_png(summary, out / "overview_expert.png"))
    written.append(save_rrd([], out / "overview_expert.rrd", summary=summary))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="objnav-demo")
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--dataset", type=Path, default=None, help="RoboTHOR 2021 dataset directory")
    written: list[Path] = []
    try:  # bad input, one line and exit 2, before any work (`make demo OUT=...` names a file, say)
        args = parser.parse_args(argv)
        output_dir(args.out, "--out")
        dataset_dir = args.dataset or default_dataset_dir()
        if dataset_dir is None:
            print("RoboTHOR 2021 episodes not found: fetch them with\n"
                  "  .venv/bin/objnav-data fetch robothor-2021 --dest data/robothor-2021\n"
                  "or set OBJNAV_ROBOTHOR_DIR to a directory holding SPLIT/episodes/*.json.gz")
        else:
            print(f"== RoboTHOR 2021 dataset analysis ({dataset_dir})")
            written += analyse_robothor(dataset_dir, args.out)
        print("== recording rollouts with the embedded simulator")
        written += record_and_view(args.out)
    except ObjnavError as exc:
        print(f"objnav-demo: error: {exc}", file=sys.stderr)
        return 2
    print("== outputs")
    for path in written:
        print(f"  {path}")
    print(f"all outputs are under {args.out.resolve()}")
    print(f"open the episodes: .venv/bin/rerun {args.out / 'episodes.rrd'}   (or, without a display: "
          f".venv/bin/objnav-view {args.out / 'recording-expert'} --serve-web, then the printed URL)")
    print(f"compare expert and random on one episode: .venv/bin/rerun {args.out / 'comparison_expert_vs_random.rrd'} "
          f"(or {args.out / 'trajectories_expert_vs_random.png'})")
    print(f"the expert recording at a glance: .venv/bin/rerun {args.out / 'overview_expert.rrd'} "
          f"(or {args.out / 'overview_expert.png'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
