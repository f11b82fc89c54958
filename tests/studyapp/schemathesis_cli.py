"""``python -m tests.studyapp.schemathesis_cli [--db-url URL] [schemathesis run options]``:
the schemathesis CLI (``--checks all``) against the app on a real uvicorn on 127.0.0.1, on a
fresh seeded database (SQLite file, or a new PostgreSQL database on the server ``--pg URL``;
the study's robot configured with a token and an agent URL nobody listens on),
logged in as an admin (one login opened here, sent by :mod:`tests.studyapp.schemathesis_hooks`).
Prints the CLI's summary and the wall time; the exit status is the CLI's, or 1 when the admin's
login no longer worked at the end (the cases after its end would have tested only 401s). Every
phase of the installed schemathesis runs unless ``--phases`` says otherwise, e.g.
``--max-examples 30 --seed 1 --phases examples,coverage,fuzzing,stateful``. The in-suite run is
test_api_schema.py."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import requests

from studyapp.main import create_app
from tests.factories import PASSWORD, make_experimenter, make_settings, migrated_db, seed_study
from tests.servers import serve
from tests.studyapp.pg import PgDatabases
from tests.studyapp.robot_helpers import TOKEN, add_robot

#: the operations whose 422s are rules the schema cannot express
CONFIG = Path(__file__).with_name("schemathesis.toml")
#: left out as in the in-suite run: they end the login, or start a minutes-long worker
EXCLUDE = ["/api/auth/logout", "/api/auth/sessions/{login_id}/revoke",
           "/api/studies/{study_id}/simjobs"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pg", help="a PostgreSQL server URL (a fresh database on it)")
    args, rest = parser.parse_known_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="crowdnav-st-"))
    pg = PgDatabases(args.pg, prefix=f"crowdnav_st_{os.getpid()}") if args.pg else None
    url = pg.create() if pg else f"sqlite:///{migrated_db(tmp / 'study.sqlite')}"
    try:
        app = create_app(make_settings(tmp / "unused.sqlite", db_url=url))
        with app.state.database.write() as s:
            add_robot(s, seed_study(s))  # agent on a closed port: its operations answer 502
            admin = make_experimenter(s, username="stadmin")
            s.commit()
            user, admin_id = admin.username, admin.id
        with serve(app) as base:
            http = requests.Session()
            login = http.post(f"{base}/api/auth/login", timeout=30,
                              json={"username": user, "password": PASSWORD})
            login.raise_for_status()
            env = {**os.environ, "SCHEMATHESIS_HOOKS": "tests.studyapp.schemathesis_hooks",
                   "CROWDNAV_ST_COOKIES": json.dumps(http.cookies.get_dict()),
                   "CROWDNAV_ST_CSRF": login.json()["csrf_token"],
                   "CROWDNAV_ST_ADMIN_ID": str(admin_id), "CROWDNAV_ST_ROBOT_TOKEN": TOKEN,
                   "PYTHONPATH": str(Path.cwd())}
            cmd = [sys.executable, "-m", "schemathesis.cli", "--config-file", str(CONFIG),
                   "run", f"{base}/openapi.json",
                   "--checks", "all", "--url", base, "--no-color",
                   *[a for p in EXCLUDE for a in ("--exclude-path", p)], *rest]
            started = time.monotonic()
            status = subprocess.run(cmd, env=env, check=False).returncode
            print(f"schemathesis_cli: exit {status}, {time.monotonic() - started:.0f} s wall")
            if http.get(f"{base}/api/auth/me", timeout=30).status_code != 200:
                print("schemathesis_cli: the admin's login ended during the run", file=sys.stderr)
                return status or 1
            return status
    finally:
        if pg:
            pg.drop(url)
            pg.close()


if __name__ == "__main__":
    raise SystemExit(main())
