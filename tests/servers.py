"""Servers for tests, in one place: a free port of 127.0.0.1, an ASGI app on a real uvicorn in
a thread, polling, and real ``crowdnav`` processes (the study app and the planner agent).

- :func:`free_port`, :func:`wait_for` (its time-out a hang guard, ``HANG_GUARD_SCALE`` x).
- :func:`serve`: run an ASGI app under uvicorn on 127.0.0.1 (lifespan on) in a thread; yields
  its base URL; stops it on exit.
- :func:`migrate_file`: ``crowdnav db upgrade`` on a SQLite file, as a process.
- :func:`app_process`, :func:`agent_process`: ``crowdnav serve`` / ``crowdnav agent --robot sim``
  as child processes (:class:`crowdnav_base.processes.ManagedProcess`: started and waited for
  until they answer, stopped with SIGINT or killed with SIGKILL), the ones ``crowdnav demo`` runs.
"""

from __future__ import annotations

import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import uvicorn

from crowdnav_base.processes import (
    ManagedProcess,
    agent_process,
    app_process,
    crowdnav_argv,
    sqlite_url,
)

__all__ = ["ManagedProcess", "agent_process", "app_process", "free_port", "migrate_file",
           "serve", "sqlite_url", "wait_for"]


def free_port() -> int:
    """A port of 127.0.0.1 that nothing listens on (now)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


#: :func:`wait_for`'s time-out is a hang guard, never a measured bound: it polls for
#: ``HANG_GUARD_SCALE`` times the nominal ``timeout_s`` (a passing test never waits longer for
#: it; a test on a machine 5x slower than an idle one still passes; issue 20 §3)
HANG_GUARD_SCALE = 5.0


def wait_for(predicate: Callable[[], object], timeout_s: float = 30.0,
             every_s: float = 0.02) -> bool:
    """Poll ``predicate()`` until true or ``HANG_GUARD_SCALE * timeout_s`` (the nominal
    ``timeout_s`` is the time on an idle machine); returns its last value as a bool. For a
    failure bound only (``assert wait_for(...)``): a bound on latency is measured and scaled
    (:mod:`tests.timing`), not polled."""
    deadline = time.monotonic() + HANG_GUARD_SCALE * timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(every_s)
    return bool(predicate())


@contextmanager
def serve(app: object, port: int = 0) -> Iterator[str]:
    """Run ``app`` under a real uvicorn on 127.0.0.1 (lifespan on; a free port unless
    ``port``) in a daemon thread; yields the base URL, stops the server on exit."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))  # type: ignore[arg-type]
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.01)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        sock.close()


def migrate_file(path: Path) -> Path:
    """``crowdnav db upgrade`` on the SQLite file ``path`` (a real process); returns it."""
    done = subprocess.run(crowdnav_argv("db", "upgrade", "--db", sqlite_url(path)),
                          check=False, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return path
