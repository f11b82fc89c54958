"""The perception speed benchmark (``crowdnav speed``'s scan -> pentagons row): its figures
are consistent with each other and with the scene it builds (no timing is asserted)."""

from __future__ import annotations

import pytest

from analysis.benchmarks.perception import scan_to_pentagons


def test_scan_to_pentagons_reports_consistent_figures() -> None:
    res = scan_to_pentagons(n_peds=8, n_steps=5)
    assert res["min_s"] <= res["median_s"] <= res["p90_s"]
    assert res["hz"] == pytest.approx(1.0 / res["median_s"])
    # 8 people 1.4-11 m away: each covers 2 asin(0.5 / d) of the 1,440 rays (>= 20 rays), and
    # no more than 1,440 rays can hit; grouping cannot make more groups than there are people
    assert 20 <= res["points"] <= 1440
    assert 1 <= res["groups"] <= 8
