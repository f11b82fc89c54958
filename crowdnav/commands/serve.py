"""``crowdnav serve``: the study app (``create_app``) under uvicorn (127.0.0.1:8000 by default).

Database: ``--db URL``, else ``$CROWDNAV_DATABASE_URL`` (or ``$CROWDNAV_DB_URL``), else the
embedded SQLite file in the user data folder. The embedded default is created and migrated on
first run (what a user starting a local app expects); an explicit database is never migrated
implicitly: the app refuses to start and names the ``crowdnav db upgrade`` command
(``--migrate`` does it here).
``--demo`` also creates an admin account and the paper's study and prints the login.

Field use (docs/deployment.md): ``--host 0.0.0.0`` for a LAN, ``--public-base-url`` for the
participant links, HTTPS with ``--tls-cert``/``--tls-key`` or behind a reverse proxy named in
``CROWDNAV_TRUSTED_PROXIES``. uvicorn's own proxy-header handling is off: the app decides which
``X-Forwarded-For`` to believe (:mod:`studyapp.core.middleware`).
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from crowdnav.commands.db import print_demo_login
from studyapp.core import migrate
from studyapp.core.config import Settings
from studyapp.errors import DatabaseNotMigrated


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", metavar="URL", default=None, help="SQLAlchemy database URL")
    parser.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="port (default 8000)")
    parser.add_argument("--migrate", action="store_true",
                        help="upgrade the database schema before starting")
    parser.add_argument("--demo", action="store_true",
                        help="create an admin account and the paper's study; print the login")
    parser.add_argument("--public-base-url", metavar="URL", default=None,
                        help="address participants reach the app at (links, QR codes)")
    parser.add_argument("--tls-cert", metavar="PEM", default=None,
                        help="certificate file: serve HTTPS (with --tls-key)")
    parser.add_argument("--tls-key", metavar="PEM", default=None, help="private key file")
    parser.add_argument("--log-level", default="info")


def build_settings(args: argparse.Namespace) -> tuple[Settings, bool]:
    """Settings from the environment and the flags; whether the db is the embedded default."""
    overrides: dict[str, object] = {}
    if args.db:
        overrides["db_url"] = args.db
    if args.host:
        overrides["host"] = args.host
    if args.port is not None:
        overrides["port"] = args.port
    for flag, name in (("public_base_url", "public_base_url"), ("tls_cert", "tls_certfile"),
                       ("tls_key", "tls_keyfile")):
        if getattr(args, flag, None):
            overrides[name] = getattr(args, flag)
    settings = Settings(**overrides)  # type: ignore[arg-type]
    embedded = not args.db and not Settings.db_url_in_env()
    return settings, embedded


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """uvicorn's options for ``settings``: bind address, TLS files, no proxy headers."""
    options: dict[str, Any] = {"host": settings.host, "port": settings.port,
                               "proxy_headers": False, "server_header": False}
    if settings.tls:
        options["ssl_certfile"] = str(settings.tls_certfile)
        options["ssl_keyfile"] = str(settings.tls_keyfile)
    return options


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from studyapp.main import create_app

    settings, embedded = build_settings(args)
    if args.migrate or embedded:
        migrate.upgrade(settings.db_url)
    if args.demo:
        print_demo_login(settings.db_url, "admin", None)
    try:
        app = create_app(settings)
    except DatabaseNotMigrated as exc:
        print(f"crowdnav serve: {exc}")
        return 2
    if not os.environ.get("CROWDNAV_SECRET_KEY"):
        print("note: CROWDNAV_SECRET_KEY is not set; a random key is used, so logins end "
              "when the server stops")
    scheme = "https" if settings.tls else "http"
    print(f"crowdnav study app on {scheme}://{settings.host}:{settings.port}/ "
          f"(API docs /docs); database {settings.db_url}")
    if settings.public_base_url:
        print(f"participant links use {settings.public_base_url}")
    uvicorn.run(app, log_level=args.log_level, **uvicorn_options(settings))
    return 0
