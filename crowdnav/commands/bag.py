"""``crowdnav bag``: ROS 2 bags of the study database's robot runs.

- ``crowdnav bag export --run PK [--db URL] [--out PATH] [--storage mcap|sqlite3]
  [--distro humble|jazzy]``: write run PK as a bag folder (``metadata.yaml`` + the storage
  file; default ``run<PK>-bag``), message definitions of that ROS 2 distribution
  (:func:`studyapp.bags.write_run_bag`, the same as ``GET /api/runs/{pk}/bag``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from crowdnav.commands.db import add_db_option, resolve_url


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    export = sub.add_parser("export", help="write a robot run as a ROS 2 bag folder")
    add_db_option(export)
    export.add_argument("--run", metavar="PK", type=int, required=True,
                        help="the run's id (robot_run.id, as in /api/runs/{pk})")
    export.add_argument("--out", metavar="PATH", type=Path, default=None,
                        help="the bag folder to write; must not exist (default run<PK>-bag)")
    export.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                        help="storage plugin (default mcap)")
    export.add_argument("--distro", choices=("humble", "jazzy"), default="jazzy",
                        help="ROS 2 distribution of the message definitions (default jazzy)")


def run(args: argparse.Namespace) -> int:
    from studyapp import bags
    from studyapp.core.db import Database, make_engine
    from studyapp.errors import StudyAppError

    out: Path = args.out or Path(f"run{args.run}-bag")
    if out.exists():
        print(f"{out}: exists already; the bag folder must be new")
        return 2
    database = Database(make_engine(resolve_url(args.db)))
    try:
        with database.read() as s:
            path = bags.write_run_bag(session=s, run_pk=args.run, path=out,
                                      storage=args.storage, distro=args.distro)
    except StudyAppError as exc:
        print(f"run {args.run}: {exc.message}")
        return 2
    finally:
        database.dispose()
    files = ", ".join(sorted(p.name for p in path.iterdir()))
    print(f"wrote {path} ({files}; {args.storage}, ROS 2 {args.distro})")
    return 0
