"""Playwright with Debian's Chromium for the browser tests (study app, reports, end to end):
the declared capability ("/usr/bin/chromium and the playwright package installed") and the
launch options.

:func:`require_browser` is called at a test module's import: outside CI a missing capability
skips the module; with ``CROWDNAV_REQUIRE_BROWSER=1`` (CI) it fails instead.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]
DESKTOP = {"viewport": {"width": 1280, "height": 1000}}
#: Playwright's default wait of a context or page (``set_default_timeout``): a hang guard, not
#: a bound (its own default 30 s, and a 15-20 s wait, failed on a machine at load 5-10)
HANG_GUARD_MS = 120_000
#: where the screenshots go (docs/img/ holds the committed copies)
SCREENS = Path(__file__).resolve().parents[1] / "out" / "screens"


def require_browser() -> None:
    missing = [what for what, present in (
        (str(CHROMIUM), CHROMIUM.exists()),
        ("the playwright package", importlib.util.find_spec("playwright") is not None),
    ) if not present]
    if not missing:
        return
    if os.environ.get("CROWDNAV_REQUIRE_BROWSER") == "1":
        raise RuntimeError(f"CROWDNAV_REQUIRE_BROWSER=1 but missing: {', '.join(missing)}")
    pytest.skip(f"not installed: {', '.join(missing)}", allow_module_level=True)


@contextmanager
def chromium() -> Iterator[Any]:
    """Headless Chromium through Playwright with :data:`CHROMIUM_ARGS` (call after
    :func:`require_browser`); closed on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                    headless=True)
        try:
            yield browser
        finally:
            browser.close()
