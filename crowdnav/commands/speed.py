"""``crowdnav speed``: simulator steps/s and LiDAR scans/s (:mod:`analysis.benchmarks.speed`).

Example::

    crowdnav speed                      # synthetic scene, 4 settings, LiDAR with 30 pedestrians
    crowdnav speed --scene zara1 --steps 500 --repeats 7 --out out/speed.csv
"""

from __future__ import annotations

import argparse

from analysis.benchmarks.speed import ACTIONS, SpeedConfig
from analysis.benchmarks.speed import run as run_speed
from crowdnav.commands.argtypes import positive_int

D = SpeedConfig  # the defaults live on the config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default=D.scene,
                        help="scene to simulate (default synthetic; real ones need the data)")
    parser.add_argument("--trials", default=D.trials, choices=("generated", "gmpc"),
                        help="trial list to take the first trial from (default generated)")
    parser.add_argument("--steps", type=positive_int, default=D.steps,
                        help=f"env steps per timed run (default {D.steps})")
    parser.add_argument("--action", choices=ACTIONS, default=D.action,
                        help="fixed robot action (default straight at the goal)")
    parser.add_argument("--scans", type=positive_int, default=D.scans,
                        help=f"LiDAR scans per timed run (default {D.scans})")
    parser.add_argument("--peds", type=positive_int, default=D.peds,
                        help=f"pedestrians in the LiDAR benchmark (default {D.peds})")
    parser.add_argument("--repeats", type=positive_int, default=D.repeats,
                        help=f"timed runs per figure; the median is reported (default {D.repeats})")
    parser.add_argument("--seed", type=int, default=D.seed, help="seed (default 0)")
    parser.add_argument("--skip-sim", action="store_true", help="only the LiDAR benchmark")
    parser.add_argument("--out", default=None, metavar="CSV", help="also write the rows here")


def run(args: argparse.Namespace) -> int:
    return run_speed(SpeedConfig(
        scene=args.scene, trials=args.trials, steps=args.steps, action=args.action,
        scans=args.scans, peds=args.peds, repeats=args.repeats, seed=args.seed,
        skip_sim=args.skip_sim, out=args.out,
    ))
