"""The suite's no-skips check (a pytest plugin, enabled by ``CROWDNAV_REQUIRE_NO_SKIPS=1``).

CI (``.ci/run``) has the shared data beside the repository and chromium installed, so every
declared capability is present and no test may skip there. With the flag set, every skipped
test or collector whose node id matches no pattern in the allowed list fails the session
(exit status 1) and the terminal summary names each one with its skip reason.

The allowed list is ``tests/allowed_skips.txt`` (``$CROWDNAV_ALLOWED_SKIPS`` names another
file): one ``fnmatch`` pattern of node ids per line, ``#`` starts a comment. It is empty today.

Under pytest-xdist the workers' reports reach the controller through the same
``pytest_runtest_logreport`` / ``pytest_collectreport`` hooks, so the check runs on the
controller only (a worker has ``config.workerinput``) and sees the whole suite.
"""

from __future__ import annotations

import fnmatch
import os
from pathlib import Path

import pytest

ENV_FLAG = "CROWDNAV_REQUIRE_NO_SKIPS"
ENV_ALLOWED = "CROWDNAV_ALLOWED_SKIPS"
DEFAULT_ALLOWED = Path(__file__).with_name("allowed_skips.txt")


def read_allowed(path: Path) -> tuple[str, ...]:
    """The patterns of ``path`` (comments and blank lines dropped); a missing file is an error."""
    patterns = []
    for line in path.read_text(encoding="utf-8").splitlines():
        pattern = line.split("#", 1)[0].strip()
        if pattern:
            patterns.append(pattern)
    return tuple(patterns)


def skip_reason(report: pytest.CollectReport | pytest.TestReport) -> str:
    """The reason pytest gives for a skip (the last element of its ``longrepr`` tuple)."""
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


class SkipCheck:
    """Records skips not on the allowed list and fails the session if there are any."""

    def __init__(self, allowed: tuple[str, ...]) -> None:
        self.allowed = allowed
        self.unexpected: dict[str, str] = {}  # node id -> reason, in report order

    def _record(self, report: pytest.CollectReport | pytest.TestReport) -> None:
        if not report.skipped or hasattr(report, "wasxfail"):
            return
        if any(fnmatch.fnmatchcase(report.nodeid, p) for p in self.allowed):
            return
        self.unexpected.setdefault(report.nodeid, skip_reason(report))

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        self._record(report)

    def pytest_collectreport(self, report: pytest.CollectReport) -> None:
        self._record(report)

    @pytest.hookimpl(trylast=True)
    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        if self.unexpected and session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED

    def pytest_terminal_summary(self, terminalreporter: pytest.TerminalReporter) -> None:
        if not self.unexpected:
            return
        terminalreporter.section(f"{ENV_FLAG}=1: skipped tests not on the allowed list", red=True)
        for nodeid, reason in self.unexpected.items():
            terminalreporter.line(f"SKIPPED {nodeid}: {reason}")
        terminalreporter.line(f"{len(self.unexpected)} unexpected skip(s); allow one only by "
                              f"adding its node id to {DEFAULT_ALLOWED.name} with a reason")


def pytest_configure(config: pytest.Config) -> None:
    """Register :class:`SkipCheck` on the controller when ``CROWDNAV_REQUIRE_NO_SKIPS=1``."""
    if os.environ.get(ENV_FLAG) != "1" or hasattr(config, "workerinput"):
        return
    path = Path(os.environ.get(ENV_ALLOWED) or DEFAULT_ALLOWED)
    config.pluginmanager.register(SkipCheck(read_allowed(path)), "crowdnav-skipcheck")
