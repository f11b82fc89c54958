"""Each page gets what its context dataclass documents, and shows it."""

import dataclasses
import re

import pytest

from studyapp.core.security import hash_token
from studyapp.models import Participant, paper_protocol
from studyapp.web import pages
from studyapp.web.render import TEMPLATES_DIR

PAGE_CLASSES = [
    pages.LoginPage,
    pages.DashboardPage,
    pages.StudyFormPage,
    pages.StudyPage,
    pages.ParticipantPage,
    pages.SessionNewPage,
    pages.RunSheetPage,
    pages.RatingPage,
]
_INCLUDE = re.compile(r'{%\s*(?:include|extends)\s+"([^"]+)"')


def _template_source(name: str, seen: set[str] | None = None) -> str:
    seen = seen if seen is not None else set()
    if name in seen:
        return ""
    seen.add(name)
    src = (TEMPLATES_DIR / name).read_text()
    return src + "".join(_template_source(n, seen) for n in _INCLUDE.findall(src))


@pytest.mark.parametrize("cls", PAGE_CLASSES, ids=lambda c: c.__name__)
def test_template_uses_every_documented_field(cls):
    src = _template_source(cls.template)
    shared = {"user", "csrf_token", "flash"} if issubclass(cls, pages.ConsoleContext) else set()
    for f in dataclasses.fields(cls):
        if f.name in shared:
            continue
        assert re.search(rf"page\.{f.name}\b", src), f"{cls.template} never uses page.{f.name}"


def _paper_session(console, n=6):
    study = console.create_paper_study()
    links = [console.register(study) for _ in range(n)]
    session = console.start_session(study)
    return study, links, session


def test_login_page(anon):
    r = anon.get("/login?next=/console/studies/new")
    page = r.context["page"]
    assert isinstance(page, pages.LoginPage)
    assert page.next_url == "/console/studies/new"
    assert f'name="next" value="{page.next_url}"' in r.text
    assert f'value="{page.csrf_token}"' in r.text


def test_dashboard_lists_studies(console):
    console.create_paper_study("Alpha")
    console.create_paper_study("Beta")
    r = console.get("/console")
    page = r.context["page"]
    assert isinstance(page, pages.DashboardPage)
    assert page.user == "exp"
    assert [s.name for s in page.studies] == ["Alpha", "Beta"]
    for s in page.studies:
        assert (s.version, s.n_participants, s.n_sessions, s.complete) == (1, 0, 0, False)
        assert s.name in r.text and s.key in r.text
        assert f'href="/console/studies/{s.id}"' in r.text


def test_new_study_form_is_prefilled_with_the_paper_protocol(console):
    r = console.get("/console/studies/new")
    page = r.context["page"]
    assert isinstance(page, pages.StudyFormPage)
    assert page.study_id is None
    proto = paper_protocol()
    v = page.values
    assert [x.strip() for x in v.scenarios.split(",")] == proto.scenarios
    assert [x.strip() for x in v.conditions.split(",")] == proto.conditions
    assert (v.trials_per_block, v.n_groups, v.group_size) == (3, 3, 2)
    assert v.counterbalancing == "paper"
    assert f'value="{", ".join(proto.scenarios)}"' in r.text
    assert 'value="edge-mpc, crowdattn-rl"' in r.text


def test_study_form_errors_name_the_field(console):
    from tests.factories import PAPER_FORM

    r = console.post("/console/studies", PAPER_FORM | {"n_groups": "three"})
    assert r.status_code == 422
    assert "n_groups" in r.context["page"].errors
    assert 'id="error-n_groups"' in r.text
    r = console.post("/console/studies", PAPER_FORM | {"conditions": "a, a"})
    assert r.status_code == 422
    assert r.context["page"].values.conditions == "a, a"


def test_study_page(console):
    study, links, session = _paper_session(console)
    r = console.get(study)
    page = r.context["page"]
    assert isinstance(page, pages.StudyPage)
    assert page.consent_version == "v1"
    assert len(page.participants) == 6
    for p in page.participants:
        assert p.code in r.text and p.url in r.text
        assert re.fullmatch(r"P-[A-Z0-9]{5}", p.code)
    assert [s.url for s in page.sessions] == [session]
    assert page.sessions[0].trials_total == 12
    assert page.status == pages.StudyStatusView(
        trials_marked=0, trials_total=12, ratings_in=0, ratings_expected=24, complete=False
    )
    assert page.status.label == "in progress"
    assert page.balance.n_sessions == 1
    # one session of the default design: Cross and Flow run the planners in opposite orders
    assert page.balance.balanced
    assert {c for _, c, _ in page.balance.cells} == {"edge-mpc", "crowdattn-rl"}
    assert dict(page.protocol_summary)["Scenarios"] == "cross, flow"
    for e in page.exports:
        assert f'href="{e.url}"' in r.text
    assert "Balance so far" in r.text


def test_participant_page_shows_link_and_qr_once(console, database):
    study = console.create_paper_study()
    r = console.post(f"{study}/participants", {"consent_version": "v2", "consent_given": "yes"})
    assert r.status_code == 303  # POST-redirect-GET
    r = console.get(r.headers["location"])
    page = r.context["page"]
    assert isinstance(page, pages.ParticipantPage)
    assert page.consent_version == "v2"
    # the link is this app's /r/<token>, and the token is the one stored (as its hash) for
    # this participant
    base, token = page.rating_url.rsplit("/r/", 1)
    assert base == "http://testserver" and token
    with database.read() as session:
        stored = session.get(Participant, page.participant_id)
        assert stored is not None and stored.token_hash == hash_token(token)
    assert "/r/" in page.rating_url and page.rating_url in r.text
    assert page.qr_svg.startswith("<svg") and '<div class="qr" id="rating-qr"><svg' in r.text
    # later views do not show the token again
    again = console.get(f"/console/participants/{page.participant_id}")
    assert again.context["page"].rating_url is None
    assert "/r/" not in again.text
    # a new link replaces the old one
    token_old = page.rating_url.rsplit("/", 1)[1]
    r = console.post(f"/console/participants/{page.participant_id}/link")
    new_url = r.context["page"].rating_url
    assert new_url and new_url != page.rating_url
    assert console.client.get(f"/r/{token_old}").status_code == 404
    assert console.client.get("/r/" + new_url.rsplit("/", 1)[1]).status_code == 200


def test_register_needs_consent(console):
    study = console.create_paper_study()
    r = console.post(f"{study}/participants", {"consent_version": "v1"})
    assert r.status_code == 422
    assert "consent_given" in r.context["page"].errors
    assert console.get(study).context["page"].participants == []


def test_session_new_page(console):
    study = console.create_paper_study()
    codes = [console.register(study) for _ in range(7)]
    r = console.get(f"{study}/sessions/new")
    page = r.context["page"]
    assert isinstance(page, pages.SessionNewPage)
    assert (page.n_groups, page.group_size) == (3, 2)
    assert len(page.participants) == len(codes) == 7
    for _pid, code in page.participants:
        assert code in r.text
    # wrong group sizes: 422 naming the groups field
    pid = page.participants[0][0]
    r = console.post(f"{study}/sessions", {f"group_{pid}": "0"})
    assert r.status_code == 422 and "groups" in r.context["page"].errors


def test_run_sheet(console):
    _study, _links, session = _paper_session(console)
    r = console.get(session)
    page = r.context["page"]
    assert isinstance(page, pages.RunSheetPage)
    assert page.blind  # the default view may face participants
    assert len(page.rows) == 12
    assert [row.seq for row in page.rows] == list(range(12))
    assert page.next_trial == page.rows[0]
    assert all(row.condition is None for row in page.rows)
    assert "edge-mpc" not in r.text and "crowdattn-rl" not in r.text
    assert {row.code for row in page.rows} == {"A", "B"}
    group_labels = {g for g, _ in page.groups}
    assert group_labels == {"A", "B", "C"}
    for row in page.rows:
        assert sorted(c.group for c in row.positions) == ["A", "B", "C"]
    # within a block each group stands once at each position
    for b in range(4):
        block = [row for row in page.rows if row.block_order == b]
        for g in group_labels:
            assert len({[c.group for c in row.positions].index(g) for row in block}) == 3
    # the experimenter's view names the planners
    r = console.get(session + "?blind=0")
    rows = r.context["page"].rows
    assert {row.condition for row in rows} == {"edge-mpc", "crowdattn-rl"}
    assert "edge-mpc" in r.text
    # marking moves "next"
    console.post(f"/console/trials/{page.rows[0].trial_id}/mark",
                 {"status": "aborted", "outcome": "intervention", "notes": "robot stopped"})
    page = console.get(session).context["page"]
    assert page.rows[0].status == "aborted" and page.rows[0].notes == "robot stopped"
    assert page.next_trial == page.rows[1]
    assert page.progress.trials_marked == 1


def test_progress_partial(console):
    _study, _links, session = _paper_session(console)
    r = console.get(session + "/progress")
    prog = r.context["progress"]
    assert isinstance(prog, pages.ProgressView)
    assert (prog.ratings_in, prog.ratings_expected) == (0, 24)
    assert len(prog.rows) == 6
    assert 'id="ratings-in">0 / 24' in r.text
    assert "<html" not in r.text  # a fragment


def test_rating_page_before_the_session(console):
    study = console.create_paper_study()
    _, link = console.register(study)
    r = console.client.get(link)
    page = r.context["page"]
    assert page.blocks == [] and not page.all_done and page.waiting_for == 1
    assert "Nothing to rate right now" in r.text and 'data-pending="1"' in r.text


def test_rating_page_blocks_open_after_marking(console):
    _study, links, session = _paper_session(console)
    client = console.client
    r = client.get(links[0][1])
    page = r.context["page"]
    assert isinstance(page, pages.RatingPage)
    assert [b.state for b in page.blocks] == ["pending"] * 4
    assert page.endpoint == "/api/p/" + links[0][1].rsplit("/", 1)[1] + "/blocks"
    assert [s.key for s in page.scales] == ["naturalness", "comfort"]
    assert 'name="viewport"' in r.text
    # mark the first block's three trials
    rows = console.get(session).context["page"].rows
    for row in rows[:3]:
        console.post(f"/console/trials/{row.trial_id}/mark",
                     {"status": "completed", "outcome": "reached_goal"})
    r = client.get(links[0][1])
    page = r.context["page"]
    assert [b.state for b in page.blocks] == ["open", "pending", "pending", "pending"]
    assert page.blocks[0].title == f"Robot {rows[0].code}, {rows[0].scenario}"
    assert r.text.count('class="rate-block') == 1
    for s in page.scales:
        for label in s.anchors.values():
            assert label in r.text
        assert r.text.count(f'name="{s.key}"') == 7


def test_app_does_not_start_without_the_console() -> None:
    """A console that fails to import fails the app's import (no console-less start)."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['studyapp.web'] = None\n"
            "try:\n    import studyapp.main\nexcept ImportError as e:\n    print('refused', e)\n"
            "else:\n    print('started')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.startswith("refused") and "studyapp.web" in out


def test_app_serves_the_console(anon) -> None:
    assert anon.get("/login").status_code == 200
    assert anon.get("/static/rating.js").status_code == 200
    assert anon.get("/console", follow_redirects=False).headers["location"].startswith("/login")
