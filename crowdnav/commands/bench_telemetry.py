"""``crowdnav bench-telemetry``: telemetry batches against a real uvicorn (a benchmark).

The benchmark is :mod:`studyapp.benchmarks.telemetry` (its docstring says what it measures).
"""

from __future__ import annotations

import argparse

from studyapp.benchmarks.telemetry import TelemetryBenchConfig
from studyapp.benchmarks.telemetry import run as run_bench

D = TelemetryBenchConfig  # the defaults live on the config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=D.duration_s,
                        help="seconds of sending")
    parser.add_argument("--runs", type=int, default=D.runs,
                        help="concurrent robot runs (one connection each)")
    parser.add_argument("--batch-samples", type=int, default=D.batch_samples,
                        help="samples per batch (the agent's 0.2 s batches at 10 Hz are 2)")
    parser.add_argument("--baseline-batch-samples", type=int, default=D.baseline_batch_samples,
                        help="a second phase at this batch size, compared with the first "
                        "(0: none)")
    parser.add_argument("--scan-points", type=int, default=D.scan_points,
                        help="downsampled scan points per sample (0: none)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary database")


def run(args: argparse.Namespace) -> int:
    return run_bench(TelemetryBenchConfig(
        duration_s=args.duration, runs=args.runs, batch_samples=args.batch_samples,
        scan_points=args.scan_points, baseline_batch_samples=args.baseline_batch_samples or None,
        keep=args.keep))
