"""The matching simulation from the console in a real browser (headless Chromium): the
experimenter starts a small job from the study page's form; the section's progress updates in
place (``static/refresh.js``, no reload) until the job is done and its summary table shows.
Screenshots go to ``test-artifacts/browser/``.

Skipped when /usr/bin/chromium or Playwright is missing; with ``CROWDNAV_REQUIRE_BROWSER=1``
(CI) either one missing fails the run instead.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.browser import DESKTOP, HANG_GUARD_MS, chromium, require_browser

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "browser"

pytestmark = pytest.mark.browser

require_browser()



@pytest.fixture
def browser() -> Iterator[object]:
    with chromium() as b:
        yield b


def test_start_a_job_and_watch_it_finish(live_server: str, database, browser) -> None:
    from studyapp.models import paper_protocol
    from tests.factories import PASSWORD, make_experimenter, make_study

    with database.write() as s:
        make_experimenter(s, username="exp")
        sid = make_study(s, protocol=paper_protocol(seed=4).model_copy(
            update={"conditions": ["straight", "ped-linear"]})).id
    page = browser.new_page(**DESKTOP)
    page.set_default_timeout(HANG_GUARD_MS)
    page.goto(f"{live_server}/console/studies/{sid}")
    page.fill("#username", "exp")
    page.fill("#password", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url(f"{live_server}/console/studies/{sid}")
    assert page.locator("#simjobs-none").is_visible()
    page.fill("#simjob_seeds", "1")
    page.select_option("#simjob_bench_source", "synthetic")
    page.click("#simjob-start")
    page.wait_for_url(f"**/console/studies/{sid}?simjob=*")
    page.locator("#simjob-live").wait_for()
    url_before = page.url
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.locator("#simjobs").screenshot(path=str(ARTIFACTS / "simjob-running.png"))
    # the panel refreshes in place: the summary appears without a reload
    page.locator("#simjobs table.simjob-summary").wait_for()
    assert page.url == url_before
    assert page.locator("#simjob-live").count() == 0
    rows = page.locator("#simjobs table.simjob-summary tbody tr")
    assert rows.count() == 8  # 2 parts x 2 planners x 2 scenarios
    assert "simulation" in rows.first.inner_text()
    page.locator("#simjobs").screenshot(path=str(ARTIFACTS / "simjob-done.png"))
    page.close()
