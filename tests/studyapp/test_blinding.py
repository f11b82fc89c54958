"""Blinding on the robot pages, by the run sheet's rule: the robot page, the live view and the
replay (its log, its events, the live stream) show a planner only as its blind code unless
``?blind=0``; start positions as who stands where. Pages from a real uvicorn on 127.0.0.1,
the replay also rendered in headless Chromium (its events are drawn by replay.js)."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import httpx
import pytest

from studyapp.core.db import Database
from studyapp.schedule import SCENARIO_POSITIONS
from studyapp.services import sessions
from studyapp.web import blinding
from tests.browser import HANG_GUARD_MS, chromium, require_browser
from tests.factories import PASSWORD, Seeded, make_experimenter
from tests.studyapp.robot_helpers import TOKEN, add_robot, add_run, sample

PLANNERS = ("edge-mpc", "crowdattn-rl")
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
TAGS = re.compile(r"<[^>]+>")


def _text(html: str) -> str:
    """What a reader sees of a page: the HTML without its tags (attributes included)."""
    return TAGS.sub(" ", html)


@pytest.fixture
def console(live_server: str, database: Database) -> Iterator[httpx.Client]:
    with database.write() as s:
        make_experimenter(s, username="exp")
    c = httpx.Client(base_url=live_server, timeout=30, follow_redirects=False)
    token = CSRF.search(c.get("/login").text).group(1)  # type: ignore[union-attr]
    r = c.post("/login", data={"csrf_token": token, "username": "exp", "password": PASSWORD})
    assert r.status_code == 303
    yield c
    c.close()


@pytest.fixture
def ended_run(database: Database, seeded: Seeded, console: httpx.Client) -> dict[str, object]:
    """The session's first trial run by edge-mpc through the agent, ended by a planner error
    that names it (the agent's own wording), its "start" event naming it too."""
    with database.write() as s:
        add_robot(s, seeded)
        run = add_run(s, seeded)
        run.planner_stand_in = None
        s.commit()
        run_pk, trial_id = run.id or 0, run.trial_id
        detail = sessions.session_detail(session=s, session_id=seeded.session.id or 0)
    block = next(b for b in detail.blocks if any(t.id == trial_id for t in b.trials))
    trial = next(t for t in block.trials if t.id == trial_id)
    groups = {g.index: g.label for g in detail.groups}
    body = {"run_id": "run-a", "seq": 0, "samples": [sample(k) for k in range(5)], "events": [
        {"t_s": 0.0, "kind": "start", "detail": "planner edge-mpc"},
        {"t_s": 0.4, "kind": "error",
         "detail": "planner edge-mpc raised ValueError: no path"}]}
    r = console.post("/api/robot/telemetry", json=body,
                     headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 200, r.text
    names = SCENARIO_POSITIONS[block.scenario.lower()]
    who = [f"{names[pos]}: group {groups[g]}" for pos in range(len(names))
           for g, p in enumerate(trial.start_positions) if p == pos]
    return {"pk": run_pk, "code": block.code, "who": who,
            "positions": list(trial.start_positions), "session": seeded.session.id}


def test_labels_by_the_run_sheets_rule(database: Database, seeded: Seeded) -> None:
    with database.read() as s:
        detail = sessions.session_detail(session=s, session_id=seeded.session.id or 0)
        labels = blinding.session_labels(session=s, session_id=seeded.session.id or 0)
    trials = [(b, t) for b in detail.blocks for t in b.trials]
    assert set(labels) == {t.id for _, t in trials}
    for b, t in trials:
        lab = labels[t.id]
        assert (lab.code, lab.scenario) == (b.code, b.scenario)
        # position i is taken by the group g with start_positions[g] == i, in position order
        names = SCENARIO_POSITIONS[b.scenario.lower()]
        parts = lab.positions.split(" · ")
        assert [p.split(": group ")[0] for p in parts] == list(names)
        for i, part in enumerate(parts):
            g = t.start_positions.index(i)
            assert part == f"{names[i]}: group {detail.groups[g].label}"


def test_redact_whole_names_only() -> None:
    text = "planner edge-mpc raised; edge-mpc-pure is another; crowdattn-rl too"
    assert blinding.redact(text, ["edge-mpc", "crowdattn-rl"], "A") == (
        "planner robot A raised; edge-mpc-pure is another; robot A too")
    assert blinding.redact(None, ["x"], "A") is None


def test_robot_page_live_and_replay_are_blind_by_default(console: httpx.Client,
                                                         ended_run: dict[str, object]) -> None:
    pk, code, sid = ended_run["pk"], ended_run["code"], ended_run["session"]
    pages = {"robot": f"/console/sessions/{sid}/robot", "live": f"/console/runs/{pk}/live",
             "replay": f"/console/runs/{pk}/replay"}
    for name, url in pages.items():
        r = console.get(url)
        assert r.status_code == 200, (name, r.text)
        text = _text(r.text)
        for planner in PLANNERS:
            assert planner not in text, (name, planner)
        assert f"robot {code}" in text or f">{code}<" in r.text, name
        assert "Show planner names (experimenter only)" in text
    # who stands where, by position names, not the indices
    for url in (pages["live"], pages["replay"]):
        html = console.get(url).text
        assert "Who stands where: " + " · ".join(ended_run["who"]) in html  # type: ignore[arg-type]
    robot_page = console.get(pages["robot"]).text
    joined = ", ".join(map(str, ended_run["positions"]))  # type: ignore[call-overload]
    assert f"start positions {joined}" not in robot_page
    assert "Who stands where: " in robot_page
    # the run's metrics as labelled: no ground truth sent (n/a), the tracked distance
    # (robot_helpers.sample: nearest tracked person at k = 4, hypot(4.3, 2.0) = 4.74 m)
    assert "Min dist. people: true / tracked" in robot_page
    assert re.search(r'class="min-dist"><span class="muted"[^>]*>n/a</span> / 4\.74 m',
                     robot_page)
    # the run's error names the planner: redacted, the rest kept
    assert f"planner robot {code} raised ValueError: no path" in robot_page
    # the replay's log and the live stream: no planner name in their texts either
    log = console.get(f"/console/runs/{pk}/log.json").json()
    assert [e["detail"] for e in log["events"]][0] == f"planner robot {code}"
    stream = console.get(f"/console/runs/{pk}/stream").text
    assert stream.startswith("data: ")
    frame = json.loads(stream.split("data: ", 1)[1].split("\n\n", 1)[0])
    assert "edge-mpc raised" not in json.dumps(frame) and frame["live"] is False


def test_unblinded_pages_name_the_planner(console: httpx.Client,
                                          ended_run: dict[str, object]) -> None:
    pk, sid = ended_run["pk"], ended_run["session"]
    for url in (f"/console/sessions/{sid}/robot?blind=0", f"/console/runs/{pk}/live?blind=0",
                f"/console/runs/{pk}/replay?blind=0"):
        text = _text(console.get(url).text)
        assert "(edge-mpc)" in text, url
        assert "Participant view (hide planner names)" in text
    # the experimenter's choice carries over: the pages' links and data URLs keep ?blind=0
    live = console.get(f"/console/runs/{pk}/live?blind=0").text
    assert f'href="/console/runs/{pk}/replay?blind=0"' in live
    assert f'data-stream="/console/runs/{pk}/stream?blind=0"' in live
    assert f'href="/console/runs/{pk}/replay"' in console.get(f"/console/runs/{pk}/live").text
    assert f'href="/console/runs/{pk}/replay?blind=0"' in console.get(
        f"/console/sessions/{sid}/robot?blind=0").text
    log = console.get(f"/console/runs/{pk}/log.json?blind=0").json()
    assert log["events"][0]["detail"] == "planner edge-mpc"
    assert console.get(f"/console/runs/{pk}/replay?blind=2").status_code == 422


def test_blinded_replay_in_chromium_shows_no_planner(live_server: str, console: httpx.Client,
                                                    ended_run: dict[str, object]) -> None:
    require_browser()
    pk, code = ended_run["pk"], ended_run["code"]
    with chromium() as browser:
        ctx = browser.new_context()
        ctx.set_default_timeout(HANG_GUARD_MS)
        ctx.add_cookies([{"name": c.name, "value": c.value or "", "url": live_server}
                         for c in console.cookies.jar])
        page = ctx.new_page()
        page.goto(f"{live_server}/console/runs/{pk}/replay")
        page.wait_for_selector("#events li")  # drawn by replay.js from log.json
        text = page.inner_text("body")
        events = page.inner_text("#events")
        live = ctx.new_page()
        live.goto(f"{live_server}/console/runs/{pk}/live")
        live.wait_for_selector("#done:not([hidden])")  # the stream said the run ended
        live_text = live.inner_text("body")
    for planner in PLANNERS:
        assert planner not in text and planner not in live_text
    assert f"planner robot {code}" in events
    assert f"robot {code}" in text and "Who stands where:" in text
