"""``crowdnav steptime``: per-planner step time with its stage breakdown, on one thread.

The benchmark is :mod:`analysis.benchmarks.steptime`; ``--out FILE`` writes the per-step rows.
"""

from __future__ import annotations

import argparse

from analysis.benchmarks.steptime import SteptimeConfig
from analysis.benchmarks.steptime import run as run_steptime
from crowdnav.commands.argtypes import ints, names

D = SteptimeConfig  # the defaults live on the config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--planners", type=names, default=None,
                        help="comma-separated registry names (default: every MPC planner)")
    parser.add_argument("--scenes", type=names, default=None,
                        help="default: eth,zara1,univ with the dataset, else synthetic")
    parser.add_argument("--perception", type=names, default=D.perception,
                        help="perfect and/or lidar (each planner only where the paper runs it)")
    parser.add_argument("--trials", type=int, default=D.trials, help="recorded trials per scene")
    parser.add_argument("--trial-ids", type=ints, default=None, metavar="I,J,...",
                        help="record these trials (rows of the trial list, from 0) instead of "
                             "--trials per scene")
    parser.add_argument("--steps", type=int, default=D.steps, help="steps per trial at most")
    parser.add_argument("--warmup", type=int, default=D.warmup,
                        help="unmeasured steps per planner")
    parser.add_argument("--dataset-root", "--data-root", dest="data_root", default=None,
                        help="ETH/UCY root (default: ../shared/datasets/eth_ucy)")
    parser.add_argument("--seed", type=int, default=D.seed)
    parser.add_argument("--out", default=None, help="write per-step rows (.csv or .parquet)")


def run(args: argparse.Namespace) -> int:
    return run_steptime(SteptimeConfig(
        planners=args.planners, scenes=args.scenes, perception=tuple(args.perception),
        trials=args.trials, steps=args.steps, warmup=args.warmup, data_root=args.data_root,
        seed=args.seed, out=args.out, trial_ids=args.trial_ids,
    ))
