"""``crowdnav demo`` stopped by SIGTERM: an error of the clean-up that the stop interrupted
ends the demo as a stop (exit 130), not with a traceback; without a SIGTERM an error is one.

The demo's own processes cannot be made to fail at the interrupted instant on purpose, so a
stand-in for :class:`crowdnav.platform.DemoRun` injects the fault (the e2e tests run the real
demo and stop it)."""

from __future__ import annotations

import io
import os
import signal

import pytest

import crowdnav.platform as platform


class _StopsBadly:
    def __init__(self, config: object, say: object) -> None:
        pass

    def run(self) -> None:
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # the handler raises here: the stop
        finally:
            raise RuntimeError("cannot join thread before it is started")


class _FailsAlone:
    def __init__(self, config: object, say: object) -> None:
        pass

    def run(self) -> None:
        raise RuntimeError("the agent did not start")


def test_an_error_after_sigterm_is_the_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(platform, "DemoRun", _StopsBadly)
    before = signal.getsignal(signal.SIGTERM)
    out = io.StringIO()
    assert platform.run_demo(object(), out) == 130  # type: ignore[arg-type]
    assert "stopped: both processes shut down" in out.getvalue()
    assert "cannot join thread" in out.getvalue()
    assert signal.getsignal(signal.SIGTERM) == before  # the old handler is back


def test_an_error_without_sigterm_is_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(platform, "DemoRun", _FailsAlone)
    with pytest.raises(RuntimeError, match="did not start"):
        platform.run_demo(object(), io.StringIO())  # type: ignore[arg-type]
