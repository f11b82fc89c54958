"""``crowdnav`` console script.

The subcommands are the modules of :mod:`crowdnav.commands` (listed in
:data:`crowdnav.commands.COMMANDS`); a subcommand's module is imported only when it is used,
so ``crowdnav --help`` stays fast. A :class:`CrowdNavError` is printed as one line
``crowdnav COMMAND: error: ...`` and the exit status is 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from crowdnav.commands import COMMANDS, module_name
from crowdnav.errors import CrowdNavError


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; only subcommand ``only`` gets its arguments (the others are listed)."""
    parser = argparse.ArgumentParser(prog="crowdnav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            importlib.import_module(module_name(name)).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the subcommand, return its exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in args_list if not a.startswith("-")), None)
    parser = build_parser(only=command if command in COMMANDS else None)
    args = parser.parse_args(args_list)
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(module_name(args.command))
    try:
        return int(module.run(args))
    except CrowdNavError as exc:
        print(f"crowdnav {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
