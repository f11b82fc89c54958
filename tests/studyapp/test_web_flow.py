"""The paper's study through the console and the rating form (HTTP level, no browser)."""

import re

from studyapp.schedule import paper_schedule
from tests.factories import rate_block


def test_paper_study_end_to_end(console):
    study = console.create_paper_study()
    people = [console.register(study) for _ in range(6)]
    session = console.start_session(study)
    sheet = console.get(session + "?blind=0").context["page"]
    # the stored plan is the schedule module's plan for this study's seed and row 0
    plan = paper_schedule(session_index=0, seed=7, scenarios=("cross", "flow"))
    assert [(r.scenario, r.condition, r.code) for r in sheet.rows] == [
        (t.scenario, t.condition, t.code) for t in plan.trials
    ]
    console.mark_all(session)
    sheet = console.get(session).context["page"]
    assert sheet.next_trial is None
    assert all(r.status == "completed" for r in sheet.rows)

    for i, (_page, link) in enumerate(people):
        form = console.client.get(link).context["page"]
        assert [b.state for b in form.blocks] == ["open"] * 4
        for b in form.blocks:
            rate_block(console.client, link, b.block_id,
                       {"naturalness": 1 + (i + b.order) % 7, "comfort": 7 - i},
                       cid=f"cid-{i}-{b.order}-0000")
        assert console.client.get(link).context["page"].all_done
        if i < 5:
            assert not console.get(study).context["page"].status.complete

    status = console.get(study)
    assert status.context["page"].status.complete
    assert 'id="study-status">study complete' in status.text
    assert console.get("/console").context["page"].studies[0].complete
    prog = console.get(session + "/progress")
    assert 'id="session-complete"' in prog.text

    # end the session: a reason is required; afterwards the study stays complete
    sid = session.rsplit("/", 1)[1]
    assert console.get(session).context["page"].status_moves == ["completed", "aborted"]
    assert console.post(f"/console/sessions/{sid}/status", {"status": "completed"}
                        ).status_code == 422
    r = console.post(f"/console/sessions/{sid}/status",
                     {"status": "completed", "reason": "all done"})
    assert r.status_code == 303
    page = console.get(session).context["page"]
    assert page.status == "completed" and page.status_moves == []
    assert "session-status-form" not in console.get(session).text
    assert console.get(study).context["page"].status.complete


def test_no_show_session_does_not_count(console):
    study = console.create_paper_study()
    for _ in range(6):
        console.register(study)
    session = console.start_session(study)
    sid = session.rsplit("/", 1)[1]
    assert console.get(session).context["page"].status_moves == ["no_show", "aborted"]
    r = console.post(f"/console/sessions/{sid}/status",
                     {"status": "no_show", "reason": "group B did not come"})
    assert r.status_code == 303
    page = console.get(study).context["page"]
    assert page.sessions[0].status == "no_show"
    assert not page.status.complete and page.status.trials_total == 0
    # marking a trial of an ended session is refused
    row = console.get(session).context["page"].rows[0]
    assert console.post(f"/console/trials/{row.trial_id}/mark",
                        {"status": "completed", "outcome": "reached_goal"}).status_code == 409


def test_resubmission_is_stored_once(console):
    study = console.create_paper_study()
    people = [console.register(study) for _ in range(6)]
    session = console.start_session(study)
    console.mark_all(session)
    link = people[0][1]
    block = console.client.get(link).context["page"].blocks[0]
    for _ in range(3):  # the offline queue may send the same screen several times
        rate_block(console.client, link, block.block_id, {"naturalness": 4, "comfort": 5},
                   cid="same-client-id-1")
    prog = console.get(session + "/progress").context["progress"]
    assert prog.ratings_in == 1
    csv = console.get(f"/api/studies/{study.rsplit('/', 1)[1]}/export/ratings.csv").text
    assert len([ln for ln in csv.splitlines()[1:] if ln.strip()]) == 2  # two items, once


def test_a_token_opens_only_its_own_forms(console):
    study = console.create_paper_study()
    people = [console.register(study) for _ in range(6)]
    session = console.start_session(study)
    console.mark_all(session)
    other_study = console.create_paper_study("Other")
    _, outsider = console.register(other_study)
    block = console.client.get(people[0][1]).context["page"].blocks[0]
    # a participant of another study cannot rate this session's block
    token = outsider.rsplit("/", 1)[1]
    r = console.client.post(f"/api/p/{token}/ratings", json={
        "block_id": block.block_id, "item": "naturalness", "value": 3,
        "client_submission_id": "outsider-0001"})
    assert r.status_code == 404
    # an unknown token: the form answers 404 and shows nothing of the study
    r = console.client.get("/r/not-a-real-token-at-all")
    assert r.status_code == 404
    assert "rate-block" not in r.text
    # the form shows the participant's own code only
    html = console.client.get(people[0][1]).text
    codes = re.findall(r"P-[A-Z0-9]{5}", html)
    assert set(codes) == {console.client.get(people[0][1]).context["page"].code}


def test_withdraw_requires_a_reason_and_is_audited(console):
    study = console.create_paper_study()
    people = [console.register(study) for _ in range(6)]
    session = console.start_session(study)
    console.mark_all(session)
    page_url, link = people[0]
    block = console.client.get(link).context["page"].blocks[0]
    rate_block(console.client, link, block.block_id, {"naturalness": 2, "comfort": 3},
               cid="withdraw-0001")
    pid = page_url.rsplit("/", 1)[1]
    r = console.post(f"/console/participants/{pid}/withdraw", {"mode": "delete"})
    assert r.status_code == 422 and "reason" in r.context["page"].errors
    r = console.post(f"/console/participants/{pid}/withdraw",
                     {"mode": "delete", "reason": "asked to stop"})
    assert r.status_code == 303
    page = console.get(page_url).context["page"]
    assert page.withdrawn and page.data_deleted and page.ratings_in == 0
    assert console.client.get(link).status_code == 404
    audit = console.get("/api/audit", headers={"Accept": "application/json"}).json()
    reasons = [e["reason"] for e in audit if e["entity"] == "participant"]
    assert "asked to stop" in reasons
    # the withdrawn participant is no longer expected to rate
    prog = console.get(session + "/progress").context["progress"]
    assert len(prog.rows) == 5 and prog.ratings_expected == 20


def test_edit_study_needs_reason(console):
    from tests.factories import PAPER_FORM

    study = console.create_paper_study()
    r = console.post(f"{study}/edit", PAPER_FORM | {"seed": "8"})
    assert r.status_code == 422 and "reason" in r.context["page"].errors
    r = console.post(f"{study}/edit", PAPER_FORM | {"seed": "8", "reason": "typo in seed"})
    assert r.status_code == 303
    assert dict(console.get(r.headers["location"]).context["page"].protocol_summary)["Seed"] == "8"
