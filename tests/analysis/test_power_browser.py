"""The power report and the pre-registration in headless Chromium: screenshots not blank,
the power figure and the tables shown (the capability rule of tests/browser.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.stats.power import PowerOptions
from studyapp.reports.power import build_power_report
from studyapp.reports.prereg import build_prereg
from tests.analysis.report_fixtures import ARTIFACTS, study_database
from tests.browser import require_browser

require_browser()

from tests.analysis.test_report_browser import _check_page  # noqa: E402  (after the check)

pytestmark = pytest.mark.browser


def test_power_and_prereg_in_chromium(tmp_path: Path) -> None:
    database, study_id = study_database(tmp_path / "study.db")
    opt = PowerOptions(n_max=16, reps=200, n_boot=10, boot_reps=50)
    power, _plan = build_power_report(database, study_id, tmp_path / "power.html", options=opt)
    _check_page(power, ARTIFACTS / "power-report.png", min_tables=3, min_images=1)
    prereg = build_prereg(database, study_id, tmp_path / "prereg.html", options=opt)
    _check_page(prereg, ARTIFACTS / "prereg.png", min_tables=6, min_images=1)
