"""`objnav-thor run SCRIPT [ARGS...]` (or `-m MODULE`): an unmodified AI2-THOR program, offline.

The program, and every Python it starts, sees the embedded controller as
`ai2thor.controller.Controller` (`objnav_data.sim.offline_thor`); its exit status is returned.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from objnav_data.errors import ObjnavError
from objnav_data.typed_config import OneLineParser


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="objnav-thor", description="Run AI2-THOR programs offline on the embedded controller.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = sub.add_parser("run", help="run a Python program with ai2thor.controller.Controller embedded",
                         description="Run SCRIPT (or -m MODULE) with its arguments; ai2thor.controller.Controller "
                                     "is the embedded controller there and in the processes it starts.")
    run.add_argument("--dataset-dir", type=Path, default=None,
                     help="the RoboTHOR episodes (SPLIT/episodes/*.json.gz) its FloorPlan_* scenes are rebuilt from "
                          "(default: $OBJNAV_ROBOTHOR_DIR, data/robothor-2021 or ../shared)")
    run.add_argument("-m", dest="module", default=None, help="run a module, as python -m does")
    run.add_argument("program", nargs=argparse.REMAINDER, help="SCRIPT [ARGS...] (or ARGS... after -m MODULE)")
    return p


def command_line(module: str | None, program: list[str]) -> list[str]:
    """The Python command line of the program, checked: a script that exists, or a module."""
    if module is not None:
        return [sys.executable, "-m", module, *program]
    if not program:
        raise ObjnavError("give the program: objnav-thor run SCRIPT.py [ARGS...] or objnav-thor run -m MODULE")
    script = Path(program[0])
    if not script.is_file():
        raise ObjnavError(f"{script}: no such script (give a Python file, or -m MODULE)")
    return [sys.executable, str(script), *program[1:]]


def main(argv: list[str] | None = None) -> int:
    from objnav_data.sim.offline_thor import ai2thor_controller_module, child_environment, dataset_root

    try:
        a = build_parser().parse_args(argv)
        cmd = command_line(a.module, a.program)
        root = dataset_root(a.dataset_dir)
        ai2thor_controller_module()  # the thor extra is there (the program imports the real package)
    except ObjnavError as exc:
        print(f"objnav-thor: error: {exc}", file=sys.stderr)
        return 2
    env = child_environment(root)
    try:
        return subprocess.call(cmd, env=env)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
