"""The pre-registration from a study made by the study app's own services: every number from
the study definition, the design service or the pilot data."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from analysis.stats.power import PowerOptions
from studyapp.reports.prereg import build_prereg, prereg_context
from tests.analysis.report_fixtures import study_database

SMALL = PowerOptions(n_max=10, reps=100, n_boot=5, boot_reps=40)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, int, Path]:
    path = tmp_path_factory.mktemp("prereg") / "study.db"
    database, study_id = study_database(path)
    return database, study_id, path


def test_context_from_the_definition(study: tuple[object, int, Path]) -> None:
    from studyapp.services import design
    from studyapp.services.sessions import build_schedule

    database, study_id, _ = study
    with database.read() as s:  # type: ignore[attr-defined]
        c = prereg_context(session=s, study_id=study_id, options=SMALL)
    proto = c.protocol
    assert [(h.scenario, h.item) for h in c.hypotheses] == [
        (sc, it) for sc in proto.scenarios for it in proto.item_keys]
    assert {(h.a, h.b) for h in c.hypotheses} == {("edge-mpc", "crowdattn-rl")}
    assert c.n_planned == 6 and c.trials_per_session == 12  # 3 groups of 2; 2 x 2 x 3 trials
    plan = build_schedule(proto, 0)
    assert c.sessions[0].blocks == tuple((b.scenario, b.condition, b.code) for b in plan.blocks)
    assert c.balance == design.planned_balance(proto) and c.balance.balanced
    # 6 participants: smallest exact p 2/64; Holm over 4 tests: 8/64 > 0.05
    assert c.smallest_p == pytest.approx(2 / 64) and c.smallest_p_holm == pytest.approx(8 / 64)
    assert not c.can_reject
    assert c.outcomes == ["reached_goal", "collision", "timeout", "intervention", "other"]
    assert ("path_length_m", "m") in c.metrics and ("step_ms_mean", "ms") in c.metrics
    # the pilot (real participants) is there: power at the planned 6 participants is known
    at6 = {r["test"]: r["power"] for r in c.power_at_planned}
    assert at6["flow / comfort"] == 0.0  # identical ratings: never a p
    assert c.power is not None and not c.power.simulated


def test_html_and_markdown(study: tuple[object, int, Path], tmp_path: Path) -> None:
    database, study_id, _ = study
    html = build_prereg(database, study_id, tmp_path / "prereg.html",
                        options=SMALL).read_text(encoding="utf-8")
    md = build_prereg(database, study_id, tmp_path / "prereg.md",
                      options=SMALL).read_text(encoding="utf-8")
    for doc in (html, md):
        assert "cross" in doc and "edge-mpc and crowdattn-rl are rated differently on comfort" \
            in doc
        assert "0.0312" in doc and "0.1250" in doc  # 2/64 and 4 x 2/64, from n = 6
        assert "no hypothesis can be supported at 0.05" in doc
        assert "very unnatural" in doc  # an anchor of the protocol's items
    assert html.count('<tr data-test="') >= 4 and 'id="needed-table"' in html
    assert '<img alt="power curve"' in html
    rows = re.findall(r"^\| H(\d) \| (\w+) \| (\w+) \|", md, flags=re.M)
    assert rows == [("1", "cross", "naturalness"), ("2", "cross", "comfort"),
                    ("3", "flow", "naturalness"), ("4", "flow", "comfort")]
    # N for 80 % power from the real pilot, derived by hand in test_power_report: 7
    assert "| cross / naturalness | 7 |" in md
    assert "<td" not in md and "**Balanced**" in md


def test_without_pilot_data(tmp_path: Path) -> None:
    from studyapp.core.db import Database, make_engine
    from studyapp.models import paper_protocol
    from tests.factories import migrated_db, seed_study, sqlite_url

    path = migrated_db(tmp_path / "fresh.db")
    database = Database(make_engine(sqlite_url(path)))
    protocol = paper_protocol(seed=3).model_copy(update={"sessions_planned": 3})
    with database.write() as s:
        study_id = seed_study(s, protocol=protocol).study.id or 0
    md = build_prereg(database, study_id, tmp_path / "p.md", options=SMALL).read_text()
    database.dispose()
    assert f"No sample-size estimate: study {study_id} has no ratings" in md
    # 3 planned sessions of 6: 18 participants; 3 sessions x 2 scenarios = 6 planner orders;
    # the within-session flip puts each planner first in one scenario of every session: 3 + 3
    assert "- Participants: 18 (3 session(s)" in md
    assert "Over the 6 planner orders" in md
    assert "crowdattn-rl first 3 time(s), edge-mpc first 3 time(s). **Balanced**" in md
    assert md.count("\n| 1 |") == 1 and "\n| 3 |" in md


def test_three_planners_compare_the_first_with_the_last(tmp_path: Path) -> None:
    """With three conditions the hypotheses name the first and the last planner, the pair
    :func:`compared_conditions` gives every report (study, power, pre-registration)."""
    from studyapp.core.db import Database, make_engine
    from studyapp.models import paper_protocol
    from studyapp.reports.study import compared_conditions
    from tests.factories import migrated_db, seed_study, sqlite_url

    protocol = paper_protocol(seed=3).model_copy(
        update={"conditions": ["edge-mpc", "group-linear", "crowdattn-rl"],
                "counterbalancing": "williams"})
    assert compared_conditions(protocol) == ("edge-mpc", "crowdattn-rl")
    path = migrated_db(tmp_path / "three.db")
    database = Database(make_engine(sqlite_url(path)))
    with database.write() as s:
        study_id = seed_study(s, protocol=protocol).study.id or 0
    with database.read() as s:
        ctx = prereg_context(session=s, study_id=study_id, options=SMALL)
    database.dispose()
    assert (ctx.a, ctx.b) == ("edge-mpc", "crowdattn-rl")
    assert {(h.a, h.b) for h in ctx.hypotheses} == {("edge-mpc", "crowdattn-rl")}
