"""``crowdnav simjob``: the matching-simulation worker.

- ``crowdnav simjob run JOB_ID [--db URL]``: run study-app job ``JOB_ID`` (the worker the app
  starts, :mod:`studyapp.services.simjobs`): the matching simulation
  (:mod:`analysis.matching`) with its progress in the database; resumes what the job's folder
  already holds. The database is ``--db``, else ``$CROWDNAV_DB_URL`` (how the app passes it),
  else the settings' default. SIGTERM stops it (cancelled, or back to queued).
"""

from __future__ import annotations

import argparse
import os

from crowdnav.commands.db import add_db_option, resolve_url


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="simjob_command", metavar="ACTION", required=True)
    run_p = sub.add_parser("run", help="run one matching-simulation job of the study app")
    run_p.add_argument("job_id", type=int, metavar="JOB_ID")
    add_db_option(run_p)


def run(args: argparse.Namespace) -> int:
    from studyapp.core.db import Database, make_engine
    from studyapp.matching_worker import run_worker
    from studyapp.services.simjobs import DB_ENV

    url = args.db or os.environ.get(DB_ENV) or resolve_url(None)
    database = Database(make_engine(url))
    try:
        return run_worker(database=database, job_id=int(args.job_id))
    finally:
        database.dispose()
