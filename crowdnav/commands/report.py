"""``crowdnav report``: the reports that go into the paper, as HTML files.

``crowdnav report bench DIR --out report.html`` (:mod:`analysis.report.bench`) and
``crowdnav report study --db URL --study ID --out report.html`` (:mod:`analysis.report.study`).
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="report_command", metavar="KIND", required=True)
    bench = sub.add_parser("bench", help="benchmark report of DIR/trials.parquet")
    bench.add_argument("dir", metavar="DIR", help="a `crowdnav bench --out` directory")
    bench.add_argument("--out", default=None, help="HTML file (default: DIR/report.html)")
    bench.add_argument("--trajectories", type=int, default=2,
                       help="trials drawn as trajectory figures (rerun; 0: none)")
    bench.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    bench.add_argument("--resamples", type=int, default=9999, help="bootstrap resamples")
    bench.add_argument("--dataset-root", default=None,
                       help="ETH/UCY root for the reruns (default: ../shared/datasets/eth_ucy)")
    study = sub.add_parser("study", help="field-study report of one study")
    study.add_argument("--db", metavar="URL", default=None,
                       help="SQLAlchemy database URL (default: $CROWDNAV_DATABASE_URL, "
                       "$CROWDNAV_DB_URL or the "
                       "embedded SQLite file)")
    study.add_argument("--study", type=int, required=True, metavar="ID", help="study id")
    study.add_argument("--out", default="study-report.html", help="HTML file")
    study.add_argument("--seed", type=int, default=0, help="seed of the power simulation")


def run(args: argparse.Namespace) -> int:
    if args.report_command == "bench":
        from pathlib import Path

        from analysis.report.bench import BenchReportOptions, build_bench_report

        out = args.out or str(Path(args.dir) / "report.html")
        path = build_bench_report(args.dir, out, BenchReportOptions(
            seed=args.seed, n_resamples=args.resamples, n_trajectories=args.trajectories,
            dataset_root=args.dataset_root))
    else:
        from analysis.report.study import StudyReportOptions, build_study_report
        from crowdnav.commands.db import resolve_url
        from studyapp.core.db import Database, make_engine

        database = Database(make_engine(resolve_url(args.db)))
        try:
            path = build_study_report(database, args.study, args.out,
                                      StudyReportOptions(seed=args.seed))
        finally:
            database.dispose()
    print(f"wrote {path}")
    return 0
