"""Console access: the accounts page (admins), member management on the study page (owners),
and write forms shown only to those the server lets write (parsed from the HTML)."""

from __future__ import annotations

from html.parser import HTMLParser

from fastapi import FastAPI
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.models import Experimenter, Role
from studyapp.services import audit
from tests.factories import Console, login, make_experimenter


class _Forms(HTMLParser):
    """The ``action`` of every POST form on a page (the header's logout form left out)."""

    def __init__(self) -> None:
        super().__init__()
        self.actions: list[str] = []
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "form" and (a.get("method") or "").lower() == "post" \
                and a.get("action") != "/logout":
            self.actions.append(a.get("action") or "")
        if tag == "a" and a.get("href"):
            self.links.append(a["href"] or "")


def forms_of(html: str) -> list[str]:
    parser = _Forms()
    parser.feed(html)
    return parser.actions


def links_of(html: str) -> list[str]:
    parser = _Forms()
    parser.feed(html)
    return parser.links


def _as(app: FastAPI, username: str) -> Console:
    return login(TestClient(app), username)


def _account(database: Database, username: str, role: Role) -> int:
    with database.write() as s:
        return make_experimenter(s, username=username, role=role).id or 0


def test_write_forms_only_for_those_who_may_write(app: FastAPI, database: Database,
                                                  console: Console) -> None:
    """exp owns the study; ed is a study observer, kim a study experimenter."""
    ed = _account(database, "ed", Role.experimenter)
    kim = _account(database, "kim", Role.experimenter)
    study_url = console.create_paper_study()
    sid = study_url.rsplit("/", 1)[1]
    participant_url, _link = console.register(study_url)
    for _ in range(5):
        console.register(study_url)
    session_url = console.start_session(study_url)
    for who, role in ((ed, "observer"), (kim, "experimenter")):
        r = console.post(f"{study_url}/members", {"experimenter_id": str(who), "role": role})
        assert r.status_code == 303, r.text
    # the owner: every form, the member forms included
    owner = forms_of(console.get(study_url).text)
    assert {f"{study_url}/participants", f"{study_url}/members",
            f"{study_url}/members/{ed}/role", f"{study_url}/members/{kim}/remove"} <= set(owner)
    # a study observer: pages without a single write form or write-only link
    observer = _as(app, "ed")
    for url in (study_url, session_url, participant_url, f"{study_url}/robot",
                f"{session_url}/robot"):
        r = observer.get(url)
        assert r.status_code == 200, url
        assert forms_of(r.text) == [], (url, forms_of(r.text))
    links = links_of(observer.get(study_url).text)
    assert f"{study_url}/edit" not in links and f"{study_url}/sessions/new" not in links
    assert "ed" in observer.get(study_url).text  # the member list is shown to members
    # ... and the server still refuses what the forms would have sent
    trial = console.get(session_url).context["page"].rows[0].trial_id  # type: ignore[attr-defined]
    for url, data in ((f"{study_url}/participants", {"consent_version": "v1",
                                                     "consent_given": "yes"}),
                      (f"/console/trials/{trial}/start", {}),
                      (f"{study_url}/members", {"experimenter_id": str(kim),
                                                "role": "owner"}),
                      (f"{study_url}/edit", {})):
        assert observer.post(url, data).status_code == 403, url
    for url in (f"{study_url}/edit", f"{study_url}/sessions/new"):
        assert observer.get(url).status_code == 403, url
    # a study experimenter: the write forms, not the member forms (and 403 on them)
    member = _as(app, "kim")
    forms = forms_of(member.get(study_url).text)
    assert f"{study_url}/participants" in forms
    assert not [f for f in forms if "/members" in f]
    assert any(f.endswith("/start") or f.endswith("/mark")
               for f in forms_of(member.get(session_url).text))
    assert member.post(f"{study_url}/members/{ed}/role", {"role": "owner"}).status_code == 403
    # the owner changes ed's role: ed may write now; removes kim: the study is gone for kim
    assert console.post(f"{study_url}/members/{ed}/role",
                        {"role": "experimenter"}).status_code == 303
    assert f"{study_url}/participants" in forms_of(observer.get(study_url).text)
    assert console.post(f"{study_url}/members/{kim}/remove").status_code == 303
    assert member.get(study_url).status_code == 404
    # the last owner keeps the owner role: 409 as the HTML error page
    exp_id = next(m.experimenter_id for m in console.get(study_url).context[  # type: ignore[attr-defined]
        "page"].members if m.username == "exp")
    r = console.post(f"{study_url}/members/{exp_id}/role", {"role": "observer"})
    assert r.status_code == 409 and r.headers["content-type"].startswith("text/html")
    assert "at least one owner" in r.text
    r = console.post(f"{study_url}/members/{exp_id}/remove")
    assert r.status_code == 409 and "at least one owner" in r.text
    assert console.post(f"{study_url}/members", {"experimenter_id": "x",
                                                 "role": "owner"}).status_code == 422
    with database.read() as s:
        fields = [e.field for e in audit.list_entries(session=s, entity="study", entity_id=sid)]
    assert fields.count("member:ed") == 2 and fields.count("member:kim") == 2


def test_global_observer_sees_no_create_links(app: FastAPI, web_accounts: None) -> None:
    obs = _as(app, "obs")
    page = obs.get("/console").text
    assert "/console/studies/new" not in links_of(page)
    assert "/console/accounts" not in links_of(page)
    assert obs.get("/console/studies/new").status_code == 403


def _row(database: Database, username: str) -> Experimenter:
    with database.read() as s:
        from sqlmodel import select

        row = s.exec(select(Experimenter).where(Experimenter.username == username)).one()
    return row


def test_accounts_page(app: FastAPI, database: Database, web_accounts: None) -> None:
    _account(database, "alice", Role.admin)
    admin = _as(app, "alice")
    page = admin.get("/console/accounts")
    assert page.status_code == 200
    rows = {a.username: a for a in page.context["page"].accounts}  # type: ignore[attr-defined]
    assert {"alice", "exp", "obs"} <= set(rows)
    assert rows["alice"].last_login and rows["obs"].last_login == ""
    assert (rows["obs"].role, rows["obs"].active) == ("observer", True)
    assert "/console/accounts" in links_of(admin.get("/console").text)
    # create
    r = admin.post("/console/accounts", {"username": "newbie", "password": "long-enough-pw",
                                         "role": "observer"})
    assert r.status_code == 303
    assert _row(database, "newbie").role is Role.observer
    r = admin.post("/console/accounts", {"username": "newbie", "password": "long-enough-pw",
                                         "role": "observer"})
    assert r.status_code == 409 and 'id="error-username"' in r.text
    r = admin.post("/console/accounts", {"username": "shorty", "password": "short",
                                         "role": "observer"})
    assert r.status_code == 422 and 'id="error-password"' in r.text
    # change role, deactivate, reactivate
    nid = _row(database, "newbie").id
    assert admin.post(f"/console/accounts/{nid}/role",
                      {"role": "experimenter"}).status_code == 303
    assert _row(database, "newbie").role is Role.experimenter
    assert admin.post(f"/console/accounts/{nid}/active", {"active": "no"}).status_code == 303
    assert _row(database, "newbie").active is False
    assert "deactivated" in admin.get("/console/accounts").text
    assert admin.post(f"/console/accounts/{nid}/active", {"active": "yes"}).status_code == 303
    assert _row(database, "newbie").active is True
    assert admin.post(f"/console/accounts/{nid}/role", {"role": "king"}).status_code == 422
    # the last active admin: 409 as the HTML error page, nothing changed
    aid = _row(database, "alice").id
    for url, data in ((f"/console/accounts/{aid}/role", {"role": "observer"}),
                      (f"/console/accounts/{aid}/active", {"active": "no"})):
        r = admin.post(url, data)
        assert r.status_code == 409 and r.headers["content-type"].startswith("text/html")
        assert "last active admin" in r.text
    assert _row(database, "alice").role is Role.admin and _row(database, "alice").active
    with database.read() as s:
        fields = [e.field for e in audit.list_entries(session=s, entity="experimenter",
                                                      entity_id=nid)]
    assert fields == ["*", "role", "active", "active"]
    # others: 403, and no link
    exp = _as(app, "exp")
    assert exp.get("/console/accounts").status_code == 403
    assert exp.post(f"/console/accounts/{nid}/active", {"active": "no"}).status_code == 403
    assert "/console/accounts" not in links_of(exp.get("/console").text)
