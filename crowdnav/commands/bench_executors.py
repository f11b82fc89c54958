"""``crowdnav bench-executors``: the same grid on local processes and on a local Dask cluster.

The benchmark is :mod:`analysis.benchmarks.executors` (its docstring says what it measures).
The grid flags are those of ``crowdnav bench``. Example (issue 12's measurement)::

    crowdnav bench-executors --planners edge-mpc --workers 2 --rounds 2

After each Dask run it prints the jobs, busy and CPU seconds of each worker and warns when one
was busy less than half as long as the busiest (issue 22; ``docs/scale-out.md``).
"""

from __future__ import annotations

import argparse

from analysis.bench import check_data
from analysis.benchmarks.executors import ExecutorBenchConfig
from analysis.benchmarks.executors import run as run_benchmark
from crowdnav.commands.argtypes import positive_int
from crowdnav.commands.bench import add_grid_arguments, config_from_args

D = ExecutorBenchConfig  # the defaults live on the config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_grid_arguments(parser)
    parser.add_argument("--rounds", type=positive_int, default=D.rounds,
                        help=f"local/dask pairs, alternating (default {D.rounds})")
    parser.add_argument("--n-empty", type=int, default=D.n_empty, metavar="N",
                        help=f"tasks for Dask's per-job overhead (default {D.n_empty}; 0: skip)")
    parser.add_argument("--task-ms", type=float, default=D.task_ms,
                        help=f"length of the second set of overhead tasks (default {D.task_ms})")
    parser.add_argument("--keep", action="store_true", help="keep the run folders")
    parser.set_defaults(out="out/bench-executors", executor="local", address=None, retries=2,
                        data="scatter")


def run(args: argparse.Namespace) -> int:
    grid = config_from_args(args)
    check_data(grid)
    run_benchmark(ExecutorBenchConfig(grid=grid, rounds=args.rounds, n_empty=args.n_empty,
                                      task_ms=args.task_ms, keep=args.keep))
    return 0
