"""``crowdnav loadtest``: rating submissions against a real uvicorn (a benchmark).

The benchmark is :mod:`studyapp.benchmarks.loadtest` (its docstring says what it measures).
"""

from __future__ import annotations

import argparse

from studyapp.benchmarks.loadtest import LoadtestConfig
from studyapp.benchmarks.loadtest import run as run_loadtest

D = LoadtestConfig  # the defaults live on the config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--requests", type=int, default=D.requests, help="total submissions")
    parser.add_argument("--clients", type=int, default=D.clients,
                        help="concurrent connections")
    parser.add_argument("--rate", type=float, default=None,
                        help="open loop: total arrival rate in req/s (Poisson); "
                             "default: closed loop")
    parser.add_argument("--duration", type=float, default=D.duration_s,
                        help="send no new request after this many seconds")
    parser.add_argument("--duplicates", type=float, default=D.duplicates,
                        help="fraction of requests that repeat an earlier submission id")
    parser.add_argument("--seed", type=int, default=D.seed)
    parser.add_argument("--keep", action="store_true", help="keep the temporary database")
    parser.add_argument("--pg-url", default=None, metavar="URL",
                        help="also run on a fresh database of this PostgreSQL server "
                             "(postgresql+psycopg://user@host:port/db; the user may create "
                             "databases) and print both side by side")
    parser.add_argument("--servers", type=int, default=D.servers,
                        help="app processes on the database (default 1)")


def run(args: argparse.Namespace) -> int:
    return run_loadtest(LoadtestConfig(
        requests=args.requests, clients=args.clients, rate=args.rate, duration_s=args.duration,
        duplicates=args.duplicates, seed=args.seed, keep=args.keep, pg_url=args.pg_url,
        servers=args.servers,
    ))
