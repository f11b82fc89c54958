"""``crowdnav ...`` subcommands as supervised child processes (the process supervisor).

- :class:`ManagedProcess`: one ``crowdnav ...`` subcommand as a child process (its output in a
  log file), started and waited for until its ready URL answers, stopped with SIGINT (then
  SIGTERM, then SIGKILL) or killed; it runs in its own session, so a Ctrl-C in the terminal
  reaches the parent only, which stops its children in order (a SIGKILLed parent cannot: then
  they keep running). The end-to-end tests and the app's simulation jobs start their
  processes with it too.
- :func:`app_process`, :func:`agent_process`: ``crowdnav serve`` and ``crowdnav agent --robot
  sim`` on 127.0.0.1.

It imports nothing of the project (:mod:`crowdnav_base`); the demo driver that starts these is
:mod:`crowdnav.platform`.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import httpx

from crowdnav_base.errors import CrowdNavError


class PlatformError(CrowdNavError):
    """A platform process did not start, died, or the app refused a demo step."""


def crowdnav_argv(*args: str) -> list[str]:
    """The command line of ``crowdnav ARGS`` with this interpreter."""
    return [sys.executable, "-m", "crowdnav.cli", *args]


@dataclass
class ManagedProcess:
    """One child process serving HTTP at ``url`` (ready when ``url + ready_path`` answers
    200). ``argv`` is the full command line; stdout and stderr go to ``log_path``; ``env``
    is added to this process's environment, then ``secret_env``: secrets (the robot token)
    go there, never on the command line (``ps`` shows it to every user)."""

    name: str
    argv: Sequence[str]
    url: str
    log_path: Path
    ready_path: str = "/health"
    env: Mapping[str, str] | None = None
    secret_env: Mapping[str, str] | None = None
    proc: subprocess.Popen[bytes] | None = field(default=None, init=False)

    def start(self, timeout_s: float = 60.0) -> ManagedProcess:
        """Start the process and wait until it is ready (:meth:`launch`, :meth:`wait_ready`)."""
        return self.launch().wait_ready(timeout_s)

    def launch(self) -> ManagedProcess:
        """Start the process (not waiting for it)."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, **(self.env or {}), **(self.secret_env or {})}
        with self.log_path.open("ab") as log:
            self.proc = subprocess.Popen(
                list(self.argv), stdout=log, stderr=subprocess.STDOUT, env=env,
                start_new_session=True)  # Ctrl-C reaches the parent only; it stops the child
        return self

    def wait_ready(self, timeout_s: float = 60.0) -> ManagedProcess:
        """Wait until ``url + ready_path`` answers 200; :class:`PlatformError` (with the log's
        tail) if the process exits first or is not ready within ``timeout_s`` (then killed)."""
        assert self.proc is not None, "not launched"
        deadline = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise PlatformError(f"{self.name} exited ({self.proc.returncode}) while "
                                    f"starting:\n{self.log_tail()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + self.ready_path, timeout=1.0).status_code == 200:
                    return self
            if time.monotonic() > deadline:
                self.kill()
                raise PlatformError(f"{self.name} not ready at {self.url} after "
                                    f"{timeout_s:g} s:\n{self.log_tail()}")
            time.sleep(0.05)

    @property
    def pid(self) -> int:
        assert self.proc is not None, "not started"
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL (a crash: no shutdown code runs) and reap."""
        if self.alive():
            assert self.proc is not None
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self, timeout_s: float = 15.0) -> int | None:
        """SIGINT (uvicorn's clean shutdown), SIGTERM after ``timeout_s``, SIGKILL after
        another 5 s; the exit status (None if never started)."""
        return stop_all([self], timeout_s)[0]

    def log_tail(self, n_chars: int = 3000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n_chars:]
        except OSError:
            return ""

    def __enter__(self) -> ManagedProcess:
        return self.start() if self.proc is None else self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


def stop_all(procs: Sequence[ManagedProcess], timeout_s: float = 15.0) -> list[int | None]:
    """Stop every process at once: SIGINT to all, then SIGTERM to those still running after
    ``timeout_s``, SIGKILL 5 s later; their exit statuses (None: never started)."""
    for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 5.0)):
        running = [p.proc for p in procs if p.alive()]
        for proc in running:
            assert proc is not None
            proc.send_signal(sig)
        deadline = time.monotonic() + wait_s
        for proc in running:
            assert proc is not None
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
    for p in procs:
        p.kill()
    return [p.proc.returncode if p.proc is not None else None for p in procs]


def sqlite_url(path: Path) -> str:
    return f"sqlite:///{path.resolve()}"


def app_process(*, db_path: Path, port: int, log_path: Path,
                secret_key: str | None = None) -> ManagedProcess:
    """``crowdnav serve`` on 127.0.0.1:``port`` on the (migrated) SQLite file ``db_path``."""
    return ManagedProcess(
        "study app", crowdnav_argv("serve", "--db", sqlite_url(db_path), "--port", str(port),
                                   "--log-level", "warning"),
        url=f"http://127.0.0.1:{port}", log_path=log_path, ready_path="/login",
        env={"CROWDNAV_SECRET_KEY": secret_key or secrets.token_urlsafe(32)})


def agent_process(*, token: str, port: int, spool_path: Path, log_path: Path,
                  speed: float = 1.0, extra: Sequence[str] = ()) -> ManagedProcess:
    """``crowdnav agent --robot sim`` on 127.0.0.1:``port`` (``speed``: real-time factor); the
    token in its environment (``CROWDNAV_AGENT_TOKEN``), not on its command line."""
    return ManagedProcess(
        "planner agent", crowdnav_argv("agent", "--robot", "sim", "--port", str(port),
                                       "--spool", str(spool_path),
                                       "--speed", f"{speed:g}", *extra),
        url=f"http://127.0.0.1:{port}", log_path=log_path,
        secret_env={"CROWDNAV_AGENT_TOKEN": token})
