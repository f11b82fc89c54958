"""Suite-wide hooks: the no-skips check of :mod:`tests.skipcheck` (CROWDNAV_REQUIRE_NO_SKIPS=1)."""

from __future__ import annotations

from tests.skipcheck import pytest_configure

__all__ = ["pytest_configure"]
