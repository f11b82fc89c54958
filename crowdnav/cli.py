"""``crowdnav`` console script.

Each subcommand lives in the package it belongs to and is imported only when used, so
``crowdnav --help`` stays fast. A subcommand module provides ``add_arguments(parser)`` and
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from planners.errors import CrowdNavError

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "bench": ("analysis.bench_cli", "run the simulation benchmark grid"),
    "speed": ("analysis.speed_cli", "simulator steps/s and LiDAR scans/s benchmark"),
    "steptime": ("analysis.steptime_cli", "per-planner step time with stage breakdown"),
    "demo": ("analysis.demo_cli", "the main job: a short benchmark on the embedded default"),
    "train": ("planners.train_cli", "train the project's own models (predictor, ...)"),
    "serve": ("studyapp.cli", "run the study app (uvicorn on 127.0.0.1:8000)"),
    "db": ("studyapp.cli_db", "database migrations (crowdnav db upgrade)"),
    "audit": ("studyapp.cli_audit", "audit log tools (crowdnav audit verify)"),
    "loadtest": ("studyapp.loadtest", "load benchmark: concurrent rating submissions to uvicorn"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="crowdnav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if command not in SUBCOMMANDS:
        command = None
    parser = build_parser(only=command)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(SUBCOMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except CrowdNavError as exc:
        print(f"crowdnav {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
