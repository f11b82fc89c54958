"""Fixtures of the agent tests (helpers, servers and the receiver are in ``helpers.py``).

- ``agent_settings(**overrides)``: settings with the test token and a spool in ``tmp_path``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from planners.agent.settings import AgentSettings
from tests.agent.helpers import TOKEN


@pytest.fixture
def agent_settings(tmp_path: Path):
    def make(**overrides: Any) -> AgentSettings:
        values: dict[str, Any] = {"token": TOKEN, "spool_path": tmp_path / "spool.sqlite"}
        values.update(overrides)
        return AgentSettings(**values)

    return make
