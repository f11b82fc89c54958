"""``crowdnav report``: the reports that go into the paper, as HTML files.

``crowdnav report bench DIR --out report.html`` (:mod:`analysis.report.bench`),
``crowdnav report study --db URL --study ID --out report.html`` (:mod:`studyapp.reports.study`),
``crowdnav report power --db URL --study ID --out power.html`` (:mod:`studyapp.reports.power`)
and ``crowdnav report prereg --db URL --study ID --out prereg.html|prereg.md``
(:mod:`studyapp.reports.prereg`).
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
    bench.add_argument("--all-rows", action="store_true",
                       help="every finished job in DIR/rows (runs that added planners one at a "
                       "time to DIR), not only the last run's trials.parquet")
    bench.add_argument("--dataset-root", default=None,
                       help="ETH/UCY root for the reruns (default: ../shared/datasets/eth_ucy)")
    bench.add_argument("--tables", metavar="FOLDER", default=None,
                       help="also write the report's tables there: paper_tables.csv, tost.csv, "
                       "mind_ratio.csv, steptime.csv and tables.md (Markdown)")
    study = sub.add_parser("study", help="field-study report of one study")
    study.add_argument("--db", metavar="URL", default=None,
                       help="SQLAlchemy database URL (default: $CROWDNAV_DATABASE_URL, "
                       "$CROWDNAV_DB_URL or the "
                       "embedded SQLite file)")
    study.add_argument("--study", type=int, required=True, metavar="ID", help="study id")
    study.add_argument("--out", default="study-report.html", help="HTML file")
    _add_planning(sub)


def _add_planning(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """``report power`` and ``report prereg`` (:mod:`studyapp.reports.power`, ``.prereg``)."""
    from crowdnav.commands.argtypes import positive_int

    for name, text, out in (("power", "power / sample size of the paired Wilcoxon design from "
                             "the study's pilot ratings", "power.html"),
                            ("prereg", "pre-registration document of one study (.html or .md)",
                             "prereg.html")):
        p = sub.add_parser(name, help=text)
        p.add_argument("--db", metavar="URL", default=None,
                       help="SQLAlchemy database URL (default: $CROWDNAV_DB_URL or the "
                       "embedded SQLite file)")
        p.add_argument("--study", type=int, required=True, metavar="ID", help="study id")
        p.add_argument("--out", default=out, help="output file" + (
            " (.md: Markdown, else HTML)" if name == "prereg" else ""))
        p.add_argument("--alpha", type=float, default=0.05, help="level of each test (0.05)")
        p.add_argument("--n-max", type=positive_int, default=40, help="largest N (40)")
        p.add_argument("--reps", type=positive_int, default=2000,
                       help="simulated studies per N (2000)")
        p.add_argument("--boot", type=int, default=200,
                       help="bootstrap pilots for the uncertainty of N (200; 0: none)")
        p.add_argument("--seed", type=int, default=0, help="seed of the simulation (0)")
        p.add_argument("--cohort", choices=("auto", "real", "simulated"), default="auto",
                       help="pilot participants (auto: real ones when any rated)")
        p.add_argument("--no-holm", action="store_true", help="no Holm correction")


def run(args: argparse.Namespace) -> int:
    if args.report_command == "bench":
        from pathlib import Path

        from analysis.report.bench import BenchReportOptions, build_bench_report

        out = args.out or str(Path(args.dir) / "report.html")
        path = build_bench_report(args.dir, out, BenchReportOptions(
            seed=args.seed, n_resamples=args.resamples, n_trajectories=args.trajectories,
            dataset_root=args.dataset_root, all_rows=args.all_rows, tables=args.tables))
        if args.tables:
            print(f"wrote the tables into {args.tables}")
    elif args.report_command in ("power", "prereg"):
        return _run_planning(args)
    else:
        from crowdnav.commands.db import resolve_url
        from studyapp.core.db import Database, make_engine
        from studyapp.reports.study import build_study_report

        database = Database(make_engine(resolve_url(args.db)))
        try:
            path = build_study_report(database, args.study, args.out)
        finally:
            database.dispose()
    print(f"wrote {path}")
    return 0


def _run_planning(args: argparse.Namespace) -> int:
    from analysis.stats.power import PowerOptions
    from crowdnav.commands.db import resolve_url
    from studyapp.core.db import Database, make_engine

    options = PowerOptions(alpha=args.alpha, n_max=args.n_max, reps=args.reps,
                           n_boot=args.boot, holm=not args.no_holm)
    database = Database(make_engine(resolve_url(args.db)))
    try:
        if args.report_command == "power":
            from studyapp.reports.power import build_power_report

            path, plan = build_power_report(database, args.study, args.out, options=options,
                                            seed=args.seed, cohort=args.cohort)
            for r in plan.result.needed.itertuples():
                print(f"{r.test}: N for {options.target:.0%} power = {plan.n_text(r.n_needed)}"
                      f" (bootstrap 95 %: {plan.n_text(r.boot_low)}.."
                      f"{plan.n_text(r.boot_high)})")
            print(f"curve {plan.result.curve_s:.1f} s, bootstrap {plan.result.boot_s:.1f} s")
        else:
            from studyapp.reports.prereg import build_prereg

            path = build_prereg(database, args.study, args.out, options=options, seed=args.seed,
                                cohort=args.cohort)
    finally:
        database.dispose()
    print(f"wrote {path}")
    return 0
