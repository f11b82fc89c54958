"""How the matching worker names the end of a run that raised (:func:`ended_by`), and the
SIGTERM helper it relies on. The end-to-end cancel is in ``test_simjobs.py``."""

from __future__ import annotations

import os
import signal

import pytest

from crowdnav_base.signals import sigterm_as_interrupt
from studyapp.matching_worker import ended_by
from studyapp.models.simjobs import SimJobStatus


def test_an_error_without_sigterm_is_a_failure_with_its_text() -> None:
    assert ended_by(ValueError("bad frame"), terminated=False) == (
        SimJobStatus.failed, "failed: ValueError: bad frame", "ValueError: bad frame")


@pytest.mark.parametrize("terminated", [False, True])
def test_the_interrupt_is_a_stop(terminated: bool) -> None:
    assert ended_by(KeyboardInterrupt(), terminated=terminated) == (SimJobStatus.queued, "", "")


def test_an_error_after_sigterm_is_the_stop_not_a_failure() -> None:
    # what clean-up cut short by the interrupt raised in a cancelled job (CI, PostgreSQL)
    err = RuntimeError("cannot join thread before it is started")
    assert ended_by(err, terminated=True) == (SimJobStatus.queued, "", "")


def test_sigterm_as_interrupt_raises_and_says_so() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with sigterm_as_interrupt() as term:
        assert term.received is False
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10_000_000):  # the handler runs at the next bytecode
                pass
        assert term.received is True
    assert signal.getsignal(signal.SIGTERM) is before
