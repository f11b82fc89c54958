"""``crowdnav bench``: run the simulation benchmark grid and print the paper-layout summary.

Example::

    crowdnav bench --planners straight,edge-mpc --scenes eth,zara1 --per-scenario 5 \\
        --modes offline,online --out out/b

Writes ``DIR/trials.parquet`` (one row per planner x setting x trial), ``DIR/summary.csv`` and
keeps ``DIR/rows/`` (one part per finished job) so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import sys

from analysis.bench import (
    ALL_SCENES,
    TRIAL_SOURCES,
    BenchConfig,
    done_keys,
    run_bench,
)
from analysis.summary import format_summary, write_summary
from planners.errors import ConfigError
from planners.types import MODES, PERCEPTIONS, SCENES, TASKS


def _names(value: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return names


def _ints(value: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(v) for v in value.split(",") if v.strip())
    except ValueError:
        msg = f"expected comma-separated integers, got {value!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if not ids:
        raise argparse.ArgumentTypeError("expected at least one trial id")
    return ids


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {n}")
    return n


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--planners", type=_names, required=True, help="comma-separated registry names"
    )
    parser.add_argument(
        "--scenes", type=_names, default=SCENES,
        help=f"comma-separated, from {', '.join(ALL_SCENES)} (default: the five ETH/UCY scenes)",
    )
    parser.add_argument("--tasks", type=_names, default=TASKS,
                        help=f"from {', '.join(TASKS)} (default: both)")
    parser.add_argument("--modes", type=_names, default=("offline",),
                        help=f"from {', '.join(MODES)} (default: offline)")
    parser.add_argument("--perception", type=_names, default=("perfect",),
                        help=f"from {', '.join(PERCEPTIONS)} (default: perfect)")
    parser.add_argument("--trials", choices=TRIAL_SOURCES, default="gmpc",
                        help="trial list: the 732 G-MPC trials or our generator (default gmpc)")
    parser.add_argument("--per-scenario", type=_positive_int, default=None, metavar="N",
                        help="first N trials of each scene x task, in list order")
    parser.add_argument("--trial-ids", type=_ints, default=None, metavar="I,J,...",
                        help="only these trial ids (rows of the trial list, from 0)")
    parser.add_argument("--time-factor", type=float, default=6.0, metavar="F",
                        help="time limit = F x straight-line travel time (default 6)")
    parser.add_argument("--workers", type=_positive_int, default=1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--out", default="out/bench", metavar="DIR",
                        help="output directory (default out/bench)")
    parser.add_argument("--dataset-root", default=None, metavar="PATH",
                        help="ETH/UCY root (default: $CROWDNAV_DATASET_ROOT or ../shared)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """The :class:`BenchConfig` of parsed ``crowdnav bench`` arguments."""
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
    )


def check_data(config: BenchConfig) -> None:
    """Fail early, in one line, when real scenes are asked for and the data is not there."""
    from planners.paths import ENV_BENCHMARKS, ENV_DATASET, benchmarks_root, dataset_root

    real = [s for s in config.scenes if s in SCENES]
    if not real:
        return
    root = dataset_root(config.dataset_root)
    if root is None or not root.is_dir():
        where = f" ({root} does not exist)" if root is not None else ""
        raise ConfigError(
            f"scene {real[0]} needs the ETH/UCY data{where}: put it at ../shared/datasets/eth_ucy "
            f"(see the README), set {ENV_DATASET} or pass --dataset-root; "
            "or run --scenes synthetic --trials generated"
        )
    if config.trials == "gmpc" and benchmarks_root() is None:
        raise ConfigError(
            "the G-MPC trial list is missing: put gmpc_v1_trials.csv in ../shared/benchmarks "
            f"(see the README) or set {ENV_BENCHMARKS}; or use --trials generated"
        )


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    check_data(config)

    def note(msg: str) -> None:
        print(f"crowdnav bench: {msg}", file=sys.stderr)

    try:
        result = run_bench(config, progress=not args.no_progress, log=note)
    except KeyboardInterrupt:
        stored = len(done_keys(config.out_dir))
        note(f"interrupted; {stored} finished jobs are stored in {config.out_dir / 'rows'}: "
             "run the same command again to resume")
        return 130
    summary, path = write_summary(result.trials, config.out_dir)
    print(format_summary(summary))
    print(f"jobs: {result.n_jobs} ({result.n_run} run, {result.n_skipped} already stored)")
    print(f"wrote {result.trials_path} ({len(result.trials)} rows) and {path}")
    return 0
