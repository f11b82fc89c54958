"""The suite's no-skips check (a pytest plugin, enabled by ``CROWDNAV_REQUIRE_NO_SKIPS=1``).

CI (``.ci/run``) has the shared data beside the repository and chromium installed, so every
declared capability is present and no test may skip there. With the flag set, every skipped
test or collector whose node id matches no pattern in the allowed list fails the session
(exit status 1) and the terminal summary names each one with its skip reason. An ``xfail``
counts like a skip (a test that is known not to pass is not run for real): an expected
failure (``XFAIL``) and an unexpected pass of a non-strict one (``XPASS``) fail the session
unless listed, whether marked (``@pytest.mark.xfail``) or called (``pytest.xfail()``).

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


def not_run_for_real(report: pytest.CollectReport | pytest.TestReport) -> tuple[str, str] | None:
    """``(kind, reason)`` for a report the rule counts (kind ``SKIPPED``, ``XFAIL`` or
    ``XPASS``), ``None`` for any other (a pass, a failure, a strict xfail that passed and
    so failed)."""
    wasxfail = getattr(report, "wasxfail", None)
    if wasxfail is not None:
        if report.skipped:
            return "XFAIL", str(wasxfail)
        if report.passed:
            return "XPASS", str(wasxfail)
        return None
    if report.skipped:
        return "SKIPPED", skip_reason(report)
    return None


class SkipCheck:
    """Records skips and xfails not on the allowed list and fails the session if there are
    any."""

    def __init__(self, allowed: tuple[str, ...]) -> None:
        self.allowed = allowed
        self.unexpected: dict[str, tuple[str, str]] = {}  # node id -> (kind, reason)

    def _record(self, report: pytest.CollectReport | pytest.TestReport) -> None:
        found = not_run_for_real(report)
        if found is None:
            return
        if any(fnmatch.fnmatchcase(report.nodeid, p) for p in self.allowed):
            return
        self.unexpected.setdefault(report.nodeid, found)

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
        terminalreporter.section(f"{ENV_FLAG}=1: skipped or xfail tests not on the allowed list",
                                 red=True)
        for nodeid, (kind, reason) in self.unexpected.items():
            terminalreporter.line(f"{kind} {nodeid}: {reason}")
        terminalreporter.line(f"{len(self.unexpected)} unexpected skip(s) or xfail(s); allow one "
                              f"only by adding its node id to {DEFAULT_ALLOWED.name} with a "
                              f"reason")


def pytest_configure(config: pytest.Config) -> None:
    """Register :class:`SkipCheck` on the controller when ``CROWDNAV_REQUIRE_NO_SKIPS=1``."""
    if os.environ.get(ENV_FLAG) != "1" or hasattr(config, "workerinput"):
        return
    path = Path(os.environ.get(ENV_ALLOWED) or DEFAULT_ALLOWED)
    config.pluginmanager.register(SkipCheck(read_allowed(path)), "crowdnav-skipcheck")
