"""SIGTERM handled like Ctrl-C (the signal helper of the demo and of the app's job workers)."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from dataclasses import dataclass


@dataclass
class Terminated:
    """Whether a SIGTERM arrived inside :func:`sigterm_as_interrupt` (set before it raises)."""

    received: bool = False


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[Terminated]:
    """Inside: SIGTERM raises :class:`KeyboardInterrupt` like Ctrl-C, so clean-up runs.

    The interrupt lands between any two bytecodes, so clean-up code can fail on a half-done
    step (a thread made but not started) and replace it with its own error; the yielded
    :class:`Terminated` says that a SIGTERM came, so callers can tell such an error from a
    failure of the work itself."""
    term = Terminated()

    def handler(signum: int, frame: object) -> None:
        term.received = True
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield term
    finally:
        signal.signal(signal.SIGTERM, old)
