"""The console's report pages (study report, pre-registration, power) carry their own
``<style>`` (the same file works saved to disk); served under the app's CSP they must still
be styled: their response allows exactly their inline styles by hash. Checked in headless
Chromium over a real uvicorn: the computed styles are the report's, and the browser reports
no CSP violation; a style the page did not ship stays blocked."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from studyapp.core.middleware import csp, inline_styles
from studyapp.main import create_app
from studyapp.models import Role
from tests.analysis.report_fixtures import study_database
from tests.browser import DESKTOP, HANG_GUARD_MS, chromium, require_browser
from tests.factories import PASSWORD, make_experimenter, make_settings
from tests.servers import serve

require_browser()

pytestmark = pytest.mark.browser

PAGES = ["report", "prereg?reps=50&boot=0", "power?reps=50&boot=0"]


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    db_path = tmp_path_factory.mktemp("reports") / "study.db"
    database, study_id = study_database(db_path)
    database.dispose()  # type: ignore[attr-defined]
    app = create_app(make_settings(db_path))
    with app.state.database.write() as s:
        make_experimenter(s, username="boss", role=Role.admin)
    with serve(app) as url:
        yield url, study_id


def _styles(page: Any) -> dict[str, str]:
    styles: dict[str, str] = page.evaluate("""() => {
        const b = getComputedStyle(document.body), h = document.querySelector('h2');
        const t = document.querySelector('table');
        return {bodyMaxWidth: b.maxWidth, bodyFont: b.fontSize,
                h2Border: h ? getComputedStyle(h).borderBottomWidth : '',
                collapse: t ? getComputedStyle(t).borderCollapse : ''};
    }""")
    return styles


def test_report_pages_are_styled_in_chromium(served: tuple[str, int]) -> None:
    base, study_id = served
    with chromium() as browser:
        context = browser.new_context(**DESKTOP)
        context.set_default_timeout(HANG_GUARD_MS)
        page = context.new_page()
        violations: list[str] = []
        page.on("console", lambda m: violations.append(m.text)
                if "Content Security Policy" in m.text else None)
        page.goto(f"{base}/login")
        page.fill("#username", "boss")
        page.fill("#password", PASSWORD)
        page.click("button[type=submit]")
        page.wait_for_url(f"{base}/console")
        for name in PAGES:
            resp = page.goto(f"{base}/console/studies/{study_id}/{name}")
            assert resp is not None and resp.status == 200, name
            assert _styles(page) == {"bodyMaxWidth": "1180px", "bodyFont": "14px",
                                     "h2Border": "2px", "collapse": "collapse"}, name
            assert "'sha256-" in resp.headers["content-security-policy"], name
        assert violations == []
        # a style the page did not ship is still refused (the hash allows only its own)
        page.evaluate("""() => { const s = document.createElement('style');
            s.textContent = 'body { max-width: 10px; }'; document.head.appendChild(s); }""")
        assert _styles(page)["bodyMaxWidth"] == "1180px"
        assert any("style" in v for v in violations)
        context.close()


def test_report_csp_names_exactly_its_styles(served: tuple[str, int]) -> None:
    base, study_id = served
    with httpx.Client(base_url=base, timeout=60) as c:
        r = c.post("/api/auth/login", json={"username": "boss", "password": PASSWORD})
        assert r.status_code == 200
        r = c.get(f"/console/studies/{study_id}/report")
        styles = inline_styles(r.text)
        assert len(styles) == 1 and "max-width: 1180px" in styles[0]
        assert r.headers["content-security-policy"] == csp(styles)
        assert "'unsafe-inline'" not in csp(styles).split("style-src ")[1].split(";")[0]
        # every other page keeps the plain policy
        assert c.get("/console").headers["content-security-policy"] == csp()
