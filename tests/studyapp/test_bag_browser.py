"""The robot page's "attach a bag" form in a real browser (Debian's headless Chromium via
Playwright) against a real uvicorn: a bare .mcap of 200 kB (past the 64 KiB body limit of
ordinary forms) without /scan is attached and the page shows the run and the warning."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlmodel import select

from studyapp.core.db import Database
from studyapp.models import Experimenter
from studyapp.models.robot import RobotRun
from tests.browser import DESKTOP, HANG_GUARD_MS, chromium, require_browser
from tests.factories import PASSWORD, Seeded
from tests.studyapp.test_bag_import_export import data_file, robot_bag

pytestmark = pytest.mark.browser
require_browser()


@pytest.fixture
def browser() -> Iterator[Any]:
    with chromium() as b:
        yield b


def test_attach_bag_in_the_browser(live_server: str, database: Database, seeded: Seeded,
                                   admin: Experimenter, browser: Any, tmp_path: Path) -> None:
    bag = data_file(robot_bag(tmp_path / "long", n=300, scan=False))
    assert bag.stat().st_size > 64 * 1024
    sid = seeded.session.id
    ctx = browser.new_context(**DESKTOP)
    ctx.set_default_timeout(HANG_GUARD_MS)
    page = ctx.new_page()
    page.goto(f"{live_server}/login")
    page.fill("#username", admin.username)
    page.fill("#password", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url(f"{live_server}/console")
    page.goto(f"{live_server}/console/sessions/{sid}/robot")
    form = page.locator("#bag-upload-form")
    form.locator('input[name="trial"]').fill("3")
    form.locator('input[name="upload"]').set_input_files(str(bag))
    form.locator("button[type=submit]").click()
    page.wait_for_selector("#bag-result")
    result = page.inner_text("#bag-result")
    assert "Attached to trial 3, attempt 1" in result
    assert "bag:upload.mcap" not in result and "bag:long.mcap" in result
    assert "300 samples" in result
    assert "no /scan in the bag" in page.inner_text("#bag-warning-1")
    page.click("#bag-result a.button")
    page.wait_for_url(f"{live_server}/console/runs/*/replay")
    with database.read() as s:
        runs = s.exec(select(RobotRun)).all()
    assert [(r.n_samples, r.source) for r in runs] == [(300, "bag:long.mcap")]
    ctx.close()
