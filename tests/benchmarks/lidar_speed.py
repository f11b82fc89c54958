"""LiDAR scans/s of :func:`planners.sim.lidar.simulate_scan` against its test oracle.

Run from the repository root (the oracle lives beside the tests, so this is no ``crowdnav``
subcommand; ``crowdnav speed`` measures the library's scan alone)::

    python -m tests.benchmarks.lidar_speed                  # 30 pedestrians, 500 scans x 5 runs
    python -m tests.benchmarks.lidar_speed --peds 60 --scans 200 --repeats 7

Both scan the same layout (:func:`analysis.benchmarks.speed.lidar_layout`: pedestrians placed
uniformly at random in a 16 m x 16 m square, at least 1 m from the scanner, fixed seed) with
noise, in this process; the oracle (:func:`tests.sim.scan_oracle.simulate_scan_naive`, a Python
loop over rays and circles) runs ``scans // 100`` scans per timed run. It prints the median
scans per wall second and per CPU second of each (one warm-up run, then ``--repeats`` timed
runs) and their ratio.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Sequence

import numpy as np

from analysis.benchmarks.speed import lidar_layout, median_rate
from planners.sim.lidar import simulate_scan
from tests.sim.scan_oracle import simulate_scan_naive

ORACLE_SHARE = 100
"""The oracle scans ``scans // ORACLE_SHARE`` times per timed run (it is that much slower)."""


def _scans(fn: Callable[..., object], peds: np.ndarray, n: int, seed: int) -> Callable[[], int]:
    def run() -> int:
        rng = np.random.default_rng(seed)
        for _ in range(n):
            fn(np.zeros(2), peds, rng=rng)
        return n

    return run


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.benchmarks.lidar_speed",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--peds", type=int, default=30, help="pedestrians (default 30)")
    parser.add_argument("--scans", type=int, default=500, help="scans per timed run (default 500)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="layout and noise seed (default 0)")
    args = parser.parse_args(argv)
    for name in ("peds", "scans", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    peds = lidar_layout(args.peds, args.seed)
    oracle_scans = max(1, args.scans // ORACLE_SHARE)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{args.peds} peds, 1440 rays, {args.repeats} timed runs; load average {load:.2f} "
          "(other processes slow these figures down)")
    fast = median_rate(_scans(simulate_scan, peds, args.scans, args.seed), args.repeats)
    slow = median_rate(_scans(simulate_scan_naive, peds, oracle_scans, args.seed), args.repeats)
    rows = [("simulate_scan (scans/s)", *fast), ("oracle, loop over rays (scans/s)", *slow),
            ("ratio simulate_scan / oracle", fast[0] / slow[0], fast[1] / slow[1])]
    print(f"{'':<34} {'per wall s':>11} {'per CPU s':>11}")
    for what, wall, cpu in rows:
        print(f"{what:<34} {wall:>11.1f} {cpu:>11.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
