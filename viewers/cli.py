"""`objnav-view PATH... [--save OUT.rrd] [--serve-web] [--png OUT.png] [--episode ID] [--compare]`.

PATH is an episode MCAP, several, or a recording directory (then `--episode` or the reader's
filters). Episodes are decoded and logged one at a time, each its own Rerun recording; with
`--compare`, the given episodes (one dataset episode run by several agents) share one recording.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from objnav_data.dataset.task import DIFFICULTIES
from objnav_data.errors import ObjnavError
from objnav_data.output_paths import output_file
from objnav_data.typed_config import OneLineParser
from objnav_data.recording.reader import Recording, RecordingError, read_episode


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="objnav-view", description="View recorded ObjectNav episodes.")
    p.add_argument("paths", nargs="+", type=Path, help="episode .mcap files or a recording directory")
    p.add_argument("--save", type=Path, help="write an .rrd instead of opening a viewer")
    p.add_argument("--serve-web", action="store_true", help="serve Rerun's web viewer on 127.0.0.1")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="data server port for --serve-web (default 9876)")
    p.add_argument("--png", type=Path, help="write a static top-down figure (matplotlib)")
    p.add_argument("--episode", action="append", help="record id or episode id (repeatable)")
    for f in ("scene", "target", "split", "policy"):
        p.add_argument(f"--{f}", help=f"with a recording directory: only this {f}")
    p.add_argument("--difficulty", choices=DIFFICULTIES, help="with a recording directory: only this difficulty")
    p.add_argument("--success", choices=["true", "false"], help="with a recording directory")
    p.add_argument("--limit", type=int, default=None, help="at most this many episodes")
    p.add_argument("--overview", action="store_true",
                   help="a recording directory at a glance: success and SPL against start distance, per target and "
                        "difficulty, episode lengths, the table of episodes")
    p.add_argument("--compare", action="store_true",
                   help="one dataset episode run by several agents: one map, frames side by side, shared plots")
    return p


def check_args(args: argparse.Namespace) -> None:
    """Options and output paths, before anything is read or written."""
    if args.limit is not None and args.limit < 1:
        raise ObjnavError(f"--limit must be at least 1, got {args.limit}")
    for flag, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        if not 1 <= port <= 65535:
            raise ObjnavError(f"{flag} must be a port from 1 to 65535, got {port}")
    if args.serve_web and args.save is None:
        for flag, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
            with socket.socket() as probe:  # taken ports fail inside Rerun's threads, after the work
                try:
                    probe.bind(("0.0.0.0", port))
                except OSError as exc:
                    raise ObjnavError(f"{flag} {port}: cannot serve on it ({exc.strerror}; another objnav-view "
                                      f"--serve-web?); pass another port") from None
    if args.save is not None:
        output_file(args.save, (".rrd",), "--save")
    if args.png is not None:
        output_file(args.png, (".png", ".svg", ".pdf"), "--png")


def episode_paths(args: argparse.Namespace) -> list[Path]:
    """The files to show, in order."""
    files: list[Path] = []
    for path in args.paths:
        if path.is_dir():
            rec = Recording(path)
            if args.episode:
                files += [rec.episode(key, frames=False).path for key in args.episode]
                continue
            filters = {f: getattr(args, f) for f in ("scene", "target", "split", "difficulty", "policy")
                       if getattr(args, f)}
            if args.success:
                filters["success"] = args.success == "true"
            files += [path / rel for rel in rec.select(**filters).column("file").to_pylist()]
        elif path.is_file():
            files.append(path)
        else:
            raise RecordingError(f"{path}: no such file or directory")
    if not files:
        raise RecordingError("no episode matches; check the paths and filters")
    return files[: args.limit] if args.limit else files


def read_episodes(files: list[Path], frames: bool = True) -> list:
    """The episodes of `files`; with several, one that no longer reads (damaged) is skipped with one
    line on stderr, so a bad file never hides the others."""
    return [ep for ep in (_read(f, frames, len(files) > 1) for f in files) if ep is not None]


def _read(path: Path, frames: bool, skip: bool):
    try:
        return read_episode(path, frames=frames)
    except RecordingError as exc:
        if not skip:
            raise
        print(f"skipped: {exc}", file=sys.stderr)
        return None


def _streams(files: list[Path], compare: bool = False, summary=None):
    """(stream, blueprint, log) per Rerun recording: one per episode, one comparison of them all, or
    the overview `summary` of a recording."""
    if summary is not None:
        from viewers.overview import log_overview, overview_blueprint, overview_stream

        stream = overview_stream(summary)
        yield stream, overview_blueprint(summary), lambda: log_overview(summary, stream)
        return
    if compare:
        from viewers.compare_rerun import agent_names, comparison_stream, compare_blueprint, log_comparison

        episodes = read_episodes(files)
        names = agent_names(episodes)
        stream = comparison_stream(episodes, names)
        yield stream, compare_blueprint(episodes, names), lambda: log_comparison(episodes, names, stream)
        return
    from viewers.episode_rerun import blueprint, episode_stream, log_episode

    for f in files:  # one episode in memory at a time
        ep = _read(f, True, len(files) > 1)
        if ep is None:
            continue
        stream = episode_stream(ep)
        yield stream, blueprint(ep), lambda ep=ep, stream=stream: log_episode(ep, stream)


def rerun_cli() -> str:
    """The `rerun` executable that comes with the installed rerun-sdk."""
    here = Path(sys.executable).with_name("rerun")
    found = str(here) if here.exists() else shutil.which("rerun")
    if not found:
        raise ObjnavError("the rerun command-line tool is not installed (it comes with rerun-sdk)")
    return found


def save_rrd(files: list[Path], out: Path, compare: bool = False, summary=None) -> Path:
    """All episodes into one .rrd, one recording each (written apart, then `rerun rrd merge`), or
    one comparison recording of them all."""
    out.parent.mkdir(parents=True, exist_ok=True)
    parts = []
    try:
        for k, (stream, bp, log) in enumerate(_streams(files, compare, summary)):
            part = out.with_name(f".{out.name}.{k}.rrd")
            stream.save(part, default_blueprint=bp)
            log()
            stream.flush()
            stream.disconnect()
            parts.append(part)
        if not parts:
            raise RecordingError("none of the episodes reads; run objnav-data verify on the recording")
        if len(parts) == 1:
            os.replace(parts[0], out)
        else:
            tmp = out.with_name(f".{out.name}.tmp")
            done = subprocess.run([rerun_cli(), "rrd", "merge", *map(str, parts), "-o", str(tmp)],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                raise ObjnavError(f"rerun rrd merge failed: {done.stderr.strip().splitlines()[-1:]}")
            os.replace(tmp, out)
    finally:
        for part in parts:
            part.unlink(missing_ok=True)
    return out


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        check_args(args)
        summary = None
        if args.overview:
            from viewers.overview import overview, save_overview_png

            if len(args.paths) != 1 or not args.paths[0].is_dir() or args.compare:
                raise ObjnavError("--overview takes one recording directory (and not --compare)")
            summary = overview(args.paths[0])
            files = []
            if args.png:
                print(f"wrote {save_overview_png(summary, args.png)} ({len(summary.rows)} episodes)")
        else:
            files = episode_paths(args)
        if args.compare:
            from viewers.compare_rerun import check_comparable

            check_comparable(read_episodes(files, frames=False))
        if args.png and summary is None:
            from viewers.episode_png import save_figure

            episodes = read_episodes(files, frames=False)
            if not episodes:
                raise RecordingError("none of the episodes reads; run objnav-data verify on the recording")
            print(f"wrote {save_figure(episodes, args.png)} ({len(episodes)} episodes)")
        if args.save:
            t0 = time.perf_counter()
            save_rrd(files, args.save, args.compare, summary)
            print(f"wrote {args.save} ({len(summary.rows) if summary else len(files)} episodes, {time.perf_counter() - t0:.1f} s); "
                  f"open it with: rerun {args.save}")
        elif args.serve_web:
            import rerun as rr

            url = server = None
            for stream, bp, log in _streams(files, args.compare, summary):
                if url is None:  # one data server; every episode is its own recording on it
                    server = stream  # the server lives as long as its stream: kept until the process ends
                    url = server.serve_grpc(grpc_port=args.grpc_port, default_blueprint=bp)
                    rr.serve_web_viewer(web_port=args.web_port, open_browser=False, connect_to=url)
                else:
                    stream.connect_grpc(url, default_blueprint=bp)
                log()
                try:
                    stream.flush(timeout_sec=30)
                except RuntimeError as exc:  # the data server did not take it (a port taken by another program)
                    raise ObjnavError(f"--serve-web: the episodes could not be sent to the viewer's data server "
                                      f"at {url} ({exc}); is --grpc-port {args.grpc_port} free?") from None
            print(f"serving {len(files)} episodes: http://127.0.0.1:{args.web_port}/?url={url}  (Ctrl-C to stop)",
                  flush=True)
            while True:
                time.sleep(3600)
        elif not args.png:
            if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
                raise ObjnavError("no display for the native viewer: use --save OUT.rrd, --serve-web or --png OUT.png")
            for stream, bp, log in _streams(files, args.compare, summary):
                stream.spawn(default_blueprint=bp)
                log()
    except ObjnavError as exc:
        print(f"objnav-view: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk or a vanished directory while writing
        print(f"objnav-view: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
