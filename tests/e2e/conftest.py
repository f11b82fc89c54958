"""Fixtures of the end-to-end tests (the processes: :mod:`tests.e2e.stack`).

- ``stack``: the study app and a sim agent as real processes on 127.0.0.1, the study's robot
  set to the agent; both stopped afterwards.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.stack import Stack


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = Stack(tmp_path)
    try:
        yield s.start()
    finally:
        s.close()
