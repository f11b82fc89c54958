"""``crowdnav db``: ``upgrade`` / ``downgrade`` / ``current`` migrations, ``seed-demo``."""

from __future__ import annotations

import argparse

from pydantic import ValidationError

from crowdnav.errors import CrowdNavError
from studyapp.core import migrate
from studyapp.core.config import Settings
from studyapp.core.db import Database, make_engine


def add_db_option(parser: argparse.ArgumentParser) -> None:
    """``--db URL`` (shared by the db and audit subcommands)."""
    parser.add_argument("--db", metavar="URL", default=None,
                        help="SQLAlchemy database URL (default: $CROWDNAV_DATABASE_URL, "
                        "$CROWDNAV_DB_URL or the "
                        "embedded SQLite file in the user data folder)")


def resolve_url(db: str | None) -> str:
    """``--db`` if given, else the settings' URL ($CROWDNAV_DATABASE_URL,
    $CROWDNAV_DB_URL or the embedded file)."""
    return db if db else Settings().db_url


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="migrate the schema to the latest revision")
    add_db_option(up)
    up.add_argument("--revision", default="head")
    down = sub.add_parser("downgrade", help="undo migrations (default: one step)")
    add_db_option(down)
    down.add_argument("--revision", default="-1")
    cur = sub.add_parser("current", help="print the database's revision and the code's head")
    add_db_option(cur)
    seed = sub.add_parser("seed-demo", help="create an admin account and the paper's study")
    add_db_option(seed)
    seed.add_argument("--username", default="admin")
    seed.add_argument("--password", default=None, help="default: a random one, printed")


def print_demo_login(db_url: str, username: str, password: str | None) -> int:
    """Seed the demo admin and study into ``db_url`` and print the login."""
    from studyapp.services.demo import seed_demo

    db = Database(make_engine(db_url))
    try:
        with db.write() as s:
            user, pw, study = seed_demo(session=s, username=username, password=password)
    except ValidationError as exc:
        fields = ", ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise CrowdNavError(f"seed-demo: {fields}") from exc
    finally:
        db.dispose()
    print(f"study: {study.name} (id {study.id}, key {study.key})")
    if pw is None:
        print(f"login: {user.username} (exists already; password unchanged)")
    else:
        print(f"login: {user.username} / {pw}")
    return 0


def run(args: argparse.Namespace) -> int:
    url = resolve_url(args.db)
    if args.db_command == "upgrade":
        migrate.upgrade(url, args.revision)
    elif args.db_command == "downgrade":
        migrate.downgrade(url, args.revision)
    elif args.db_command == "seed-demo":
        migrate.check_schema(make_engine(url), url)
        return print_demo_login(url, args.username, args.password)
    engine = make_engine(url)
    try:
        current = migrate.current_revision(engine)
    finally:
        engine.dispose()
    print(f"{url}: revision {current or '(none)'} (head {migrate.head_revision()})")
    return 0
