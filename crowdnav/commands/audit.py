"""``crowdnav audit``: the audit log's hash chain.

- ``crowdnav audit verify [--db URL] [--head FILE]``: check the chain and the audited values
  (exit 1 if broken); with ``--head``, also that the chain still reaches that exported head (a
  deleted tail is detected).
- ``crowdnav audit head [--db URL] [--out FILE]``: print (or write) the chain's head as JSON, to
  keep outside the database (``GET /api/audit/head`` answers the same).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pydantic import ValidationError

from crowdnav.commands.db import add_db_option, resolve_url
from studyapp.core.db import Database, make_engine
from studyapp.errors import HeadFileError
from studyapp.models import AuditHead, AuditVerification
from studyapp.services.audit import head, verify_chain


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="audit_command", metavar="ACTION", required=True)
    verify = sub.add_parser("verify", help="verify the hash chain; print the first broken row")
    add_db_option(verify)
    verify.add_argument("--head", metavar="FILE", type=Path, default=None,
                        help="an exported head (crowdnav audit head): the chain must still "
                        "reach it")
    show = sub.add_parser("head", help="print the chain's head (JSON) to keep outside the db")
    add_db_option(show)
    show.add_argument("--out", metavar="FILE", type=Path, default=None,
                      help="write the head to FILE instead of printing it")


def read_head(path: Path) -> AuditHead:
    """The :class:`AuditHead` in the JSON file ``path``; :class:`HeadFileError` naming the file
    (and line) when it is missing or not a head."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise HeadFileError(f"{path}: cannot read the head file: {exc.strerror}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise HeadFileError(f"{path}:{exc.lineno}: not JSON: {exc.msg}") from exc
    try:
        return AuditHead.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise HeadFileError(f"{path}: not an audit head: {where}: {first['msg']}") from exc


def _report(result: AuditVerification) -> int:
    if result.ok:
        print(f"audit log OK: {result.rows} rows, chain intact")
        return 0
    at = f" at row {result.first_broken_id}" if result.first_broken_id is not None else ""
    print(f"audit log BROKEN{at}: {result.problem} ({result.rows} rows read)")
    return 1


def run(args: argparse.Namespace) -> int:
    expected = read_head(args.head) if getattr(args, "head", None) is not None else None
    db = Database(make_engine(resolve_url(args.db)))
    try:
        with db.read() as s:
            if args.audit_command == "head":
                current = head(session=s)
            else:
                result = verify_chain(session=s, expected_head=expected)
    finally:
        db.dispose()
    if args.audit_command == "verify":
        return _report(result)
    text = current.model_dump_json(indent=2)
    if args.out is not None:
        args.out.write_text(text + "\n", encoding="utf-8")
        print(f"audit head: row {current.last_id} of {current.rows}, written to {args.out}")
    else:
        print(text)
    return 0
