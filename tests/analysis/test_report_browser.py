"""Both reports in headless Chromium (Playwright): screenshots not blank, tables and figures
shown; the study report also through the console (view + download).

Skipped when /usr/bin/chromium or Playwright is missing; with ``CROWDNAV_REQUIRE_BROWSER=1``
(CI) either one missing fails the run instead (the rule of tests/studyapp/test_browser.py).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.report.bench import BenchReportOptions, build_bench_report
from studyapp.reports.study import build_study_report
from tests.analysis.report_fixtures import ARTIFACTS, small_bench, study_database
from tests.browser import CHROMIUM, HANG_GUARD_MS, require_browser

require_browser()

import numpy as np  # noqa: E402
import playwright.sync_api as pw  # noqa: E402  (after the capability check)
from PIL import Image  # noqa: E402

pytestmark = pytest.mark.browser


def _check_page(html_path: Path, shot: Path, *, min_tables: int, min_images: int) -> None:
    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                    args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.set_default_timeout(HANG_GUARD_MS)
            page.goto(html_path.resolve().as_uri())
            shown = page.evaluate("""() => [...document.images].filter(
                i => i.complete && i.naturalWidth > 100 && i.getBoundingClientRect().width > 100
            ).length""")
            tables = page.locator("table").count()
            shot.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert shown >= min_images and tables >= min_tables
    pixels = np.asarray(Image.open(shot).convert("L"), float)
    assert pixels.shape[0] > 1500  # a long page, not an error message
    assert pixels.std() > 20 and (pixels < 128).mean() > 0.01  # not blank: text and figures


def test_bench_report_in_chromium(tmp_path: Path) -> None:
    out = small_bench(tmp_path / "bench")
    html = build_bench_report(out, out / "report.html",
                              BenchReportOptions(n_resamples=999, n_trajectories=1))
    _check_page(html, ARTIFACTS / "bench-report.png", min_tables=5, min_images=2)


def test_study_report_in_chromium(tmp_path: Path) -> None:
    database, study_id = study_database(tmp_path / "study.db")
    html = build_study_report(database, study_id, tmp_path / "report.html")
    _check_page(html, ARTIFACTS / "study-report.png", min_tables=8, min_images=3)


def test_study_report_from_the_console(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from studyapp.main import create_app
    from studyapp.models import Role
    from tests.factories import login, make_experimenter, make_settings

    db_path = tmp_path / "study.db"
    database, study_id = study_database(db_path)
    database.dispose()  # type: ignore[attr-defined]
    app = create_app(make_settings(db_path))
    with app.state.database.write() as s:
        make_experimenter(s, username="boss", role=Role.admin)  # admins see every study
    with TestClient(app) as client:
        console = login(client, username="boss")
        page = console.get(f"/console/studies/{study_id}")
        assert f'/console/studies/{study_id}/report"' in page.text
        view = console.get(f"/console/studies/{study_id}/report")
        assert view.status_code == 200 and 'id="wilcoxon-real"' in view.text
        assert "attachment" not in view.headers.get("content-disposition", "")
        down = console.get(f"/console/studies/{study_id}/report?download=1")
        assert down.status_code == 200
        assert down.headers["content-disposition"].startswith("attachment")
        assert console.get("/console/studies/999/report").status_code == 404
