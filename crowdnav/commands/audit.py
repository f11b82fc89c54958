"""``crowdnav audit verify [--db URL]``: check the audit log's hash chain (exit 1 if broken)."""

from __future__ import annotations

import argparse

from crowdnav.commands.db import add_db_option, resolve_url
from studyapp.core.db import Database, make_engine
from studyapp.services.audit import verify_chain


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="audit_command", metavar="ACTION", required=True)
    verify = sub.add_parser("verify", help="verify the hash chain; print the first broken row")
    add_db_option(verify)


def run(args: argparse.Namespace) -> int:
    db = Database(make_engine(resolve_url(args.db)))
    try:
        with db.read() as s:
            result = verify_chain(session=s)
    finally:
        db.dispose()
    if result.ok:
        print(f"audit log OK: {result.rows} rows, chain intact")
        return 0
    print(f"audit log BROKEN at row {result.first_broken_id}: {result.problem} "
          f"({result.rows} rows read)")
    return 1
