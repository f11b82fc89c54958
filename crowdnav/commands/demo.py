"""``crowdnav demo``: the main job for a fresh machine, today ``crowdnav bench demo``.

The same flags and behaviour as ``crowdnav bench demo`` (:mod:`analysis.bench.demo`): a short
benchmark on the embedded synthetic scene, no shared data needed; a planner that raises makes
it fail, naming the planner and its error.
"""

from __future__ import annotations

import argparse

from crowdnav.commands.bench import add_demo_arguments, run_demo_command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_demo_arguments(parser)


def run(args: argparse.Namespace) -> int:
    return run_demo_command(args)
