"""``crowdnav bench``: the simulation benchmark grid; ``crowdnav bench demo``: the short demo.

Example::

    crowdnav bench --planners straight,edge-mpc --scenes eth,zara1 --per-scenario 5 \\
        --modes offline,online --out out/b

Writes ``DIR/trials.parquet`` (one row per planner x setting x trial), ``DIR/summary.csv`` and
keeps ``DIR/rows/`` (one part per finished job) so an interrupted run resumes where it stopped.
``--executor dask`` runs the jobs on a Dask cluster (``--address tcp://host:8786``, or a local
one of ``--workers`` processes); ``--sweep edge-mpc.edge_offset_m=0.5,1.0 --sweep horizon=6,8``
runs every combination of planner config values (docs/scale-out.md).
``crowdnav bench demo [--trials N --planners ... --out DIR]`` runs :mod:`analysis.bench.demo`
(synthetic scene, no shared data needed) and fails, naming each planner and its error, if a
planner raises.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from analysis.bench import (
    ALL_SCENES,
    TRIAL_SOURCES,
    BenchConfig,
    BenchConfigError,
    check_data,
    done_keys,
    run_bench,
)
from analysis.bench.config import DATA_MODES, EXECUTORS, parse_sweep
from analysis.bench.demo import DEMO_CANDIDATES, demo_config, run_demo
from analysis.summary import format_summary, write_summary
from crowdnav.commands.argtypes import ints, names, positive_int
from planners.types import MODES, PERCEPTIONS, SCENES, TASKS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_grid_arguments(parser)
    parser.add_argument("--out", default="out/bench", metavar="DIR",
                        help="output directory (default out/bench)")
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help="local processes (default) or a Dask distributed cluster")
    parser.add_argument("--address", default=None, metavar="URL",
                        help="Dask scheduler to connect to (default: start a local cluster of "
                             "--workers processes)")
    parser.add_argument("--retries", type=int, default=2, metavar="N",
                        help="retries of a job that raised, on the cluster (default 2)")
    parser.add_argument("--data", choices=DATA_MODES, default="scatter",
                        help="how cluster workers get data and checkpoints: scatter (sent once, "
                             "default) or path (each worker reads its own paths)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sub = parser.add_subparsers(dest="bench_command", metavar="demo")
    demo = sub.add_parser("demo", help="the short benchmark on the embedded synthetic scene",
                          description="the short benchmark on the embedded synthetic scene")
    add_demo_arguments(demo)


def add_grid_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags that choose the grid (planners, trials, settings, workers, sweeps), also those
    of ``crowdnav bench-executors``."""
    parser.add_argument("--planners", type=names, default=None,
                        help="comma-separated registry names (required without 'demo')")
    parser.add_argument(
        "--scenes", type=names, default=SCENES,
        help=f"comma-separated, from {', '.join(ALL_SCENES)} (default: the five ETH/UCY scenes)",
    )
    parser.add_argument("--tasks", type=names, default=TASKS,
                        help=f"from {', '.join(TASKS)} (default: both)")
    parser.add_argument("--modes", type=names, default=("offline",),
                        help=f"from {', '.join(MODES)} (default: offline)")
    parser.add_argument("--perception", type=names, default=("perfect",),
                        help=f"from {', '.join(PERCEPTIONS)} (default: perfect)")
    parser.add_argument("--trials", choices=TRIAL_SOURCES, default="gmpc",
                        help="trial list: the 732 G-MPC trials or our generator (default gmpc)")
    parser.add_argument("--per-scenario", type=positive_int, default=None, metavar="N",
                        help="first N trials of each scene x task, in list order")
    parser.add_argument("--trial-ids", type=ints, default=None, metavar="I,J,...",
                        help="only these trial ids (rows of the trial list, from 0)")
    parser.add_argument("--time-factor", type=float, default=6.0, metavar="F",
                        help="time limit = F x straight-line travel time (default 6)")
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--dataset-root", default=None, metavar="PATH",
                        help="ETH/UCY root (default: $CROWDNAV_DATASET_ROOT or ../shared)")
    parser.add_argument("--sweep", type=sweep_arg, action="append", default=[],
                        metavar="KEY=V1,V2,...",
                        help="planner config values to run in every combination; KEY is a "
                             "config field (horizon) or planner.field (edge-mpc.edge_offset_m); "
                             "repeatable")


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``crowdnav bench demo`` (also those of ``crowdnav demo``)."""
    parser.add_argument("--out", default="out/demo", metavar="DIR",
                        help="output directory (default out/demo)")
    parser.add_argument("--trials", type=positive_int, default=3, metavar="N",
                        help="trials per task (flow, cross) of the synthetic scene (default 3)")
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    parser.add_argument("--planners", type=names, default=None,
                        help="override the planner list (default: " + ", ".join(
                            DEMO_CANDIDATES) + " where registered)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def sweep_arg(text: str) -> tuple[str, tuple[Any, ...]]:
    """argparse type of ``--sweep``: :func:`analysis.bench.config.parse_sweep`."""
    try:
        return parse_sweep(text)
    except BenchConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """The :class:`BenchConfig` of parsed ``crowdnav bench`` arguments."""
    if args.planners is None:
        raise BenchConfigError("--planners is required (comma-separated registry names); "
                               "'crowdnav bench demo' runs the demo")
    return BenchConfig(
        planners=args.planners,
        scenes=args.scenes,
        tasks=args.tasks,
        modes=args.modes,
        perceptions=args.perception,
        trials=args.trials,
        per_scenario=args.per_scenario,
        trial_ids=args.trial_ids,
        time_factor=args.time_factor,
        seed=args.seed,
        workers=args.workers,
        dataset_root=args.dataset_root,
        out=args.out,
        sweep=tuple(args.sweep),
        executor=args.executor,
        address=args.address,
        retries=args.retries,
        data=args.data,
    )


def _note(msg: str) -> None:
    print(f"crowdnav bench: {msg}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    if args.bench_command == "demo":
        return run_demo_command(args)
    config = config_from_args(args)
    check_data(config)
    try:
        result = run_bench(config, progress=not args.no_progress, log=_note)
    except KeyboardInterrupt:
        stored = len(done_keys(config.out_dir))
        _note(f"interrupted; {stored} finished jobs are stored in {config.out_dir / 'rows'}: "
              "run the same command again to resume")
        return 130
    table = result.trials
    if config.sweep:  # one summary row per planner and combination
        table = table.assign(planner=table["planner"] + " " + table["sweep"])
    summary, path = write_summary(table, config.out_dir)
    print(format_summary(summary))
    print(f"jobs: {result.n_jobs} ({result.n_run} run, {result.n_skipped} already stored)")
    print(f"wrote {result.trials_path} ({len(result.trials)} rows) and {path}")
    return 0


def run_demo_command(args: argparse.Namespace) -> int:
    """``crowdnav bench demo`` / ``crowdnav demo``: run the demo and print its table."""
    config = demo_config(args.out, args.trials, args.workers, args.planners)
    print(f"crowdnav demo: {', '.join(config.planners)} on the synthetic scene, "
          f"{args.trials} trial(s) per task, offline + online, perfect perception")
    result = run_demo(config, progress=not args.no_progress, log=_note)
    print(format_summary(result.summary))
    print(f"wrote {result.bench.trials_path}, {result.summary_path}, {result.figure_path}")
    return 0
