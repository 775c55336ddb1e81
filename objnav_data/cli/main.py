"""`objnav-data`: one sub-command per module of `objnav_data.cli`.

Every `ObjnavError` (bad user input) becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import sys

from objnav_data.cli import export, fetch, generate, index, lengths, repair, sim_check, splits, steps, verify
from objnav_data.errors import ObjnavError
from objnav_data.typed_config import OneLineParser

COMMANDS = (splits, lengths, fetch, generate, sim_check, index, steps, verify, repair, export)


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="objnav-data", description="ObjectNav dataset tools.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except ObjnavError as exc:
        print(f"objnav-data: error: {exc}", file=sys.stderr)
        return 2
    try:
        return args.run(args) or 0
    except ObjnavError as exc:
        print(f"objnav-data {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a vanished directory
        print(f"objnav-data {args.command}: error: {exc.filename or ''}: {exc.strerror or exc}; nothing finished "
              "was lost (make room and run it again)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"objnav-data {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
