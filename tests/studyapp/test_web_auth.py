"""Console access control: login redirects, CSRF on every form, roles, throttling."""

import re

import pytest

from tests.factories import PASSWORD, add_console_accounts, csrf_of, login, make_settings

CONSOLE_GETS = [
    "/console",
    "/console/studies/new",
    "/console/studies/1",
    "/console/studies/1/edit",
    "/console/studies/1/sessions/new",
    "/console/participants/1",
    "/console/sessions/1",
    "/console/sessions/1/progress",
]
CONSOLE_POSTS = [
    "/console/studies",
    "/console/studies/1/edit",
    "/console/studies/1/participants",
    "/console/participants/1/link",
    "/console/participants/1/withdraw",
    "/console/studies/1/sessions",
    "/console/trials/1/mark",
    "/console/sessions/1/status",
    "/logout",
]


@pytest.mark.parametrize("url", CONSOLE_GETS)
def test_console_pages_redirect_to_login(anon, url):
    r = anon.get(url, follow_redirects=False)
    assert r.status_code == 303
    assert r.headers["location"].startswith("/login?next=")
    assert url.replace("/", "%2F") in r.headers["location"] or url in r.headers["location"]


@pytest.mark.parametrize("url", CONSOLE_POSTS)
def test_console_posts_redirect_to_login(anon, url):
    r = anon.post(url, data={}, follow_redirects=False)
    assert r.status_code == 303
    assert r.headers["location"].startswith("/login")


def test_post_without_csrf_is_403(console):
    console.create_paper_study()
    for url in CONSOLE_POSTS:
        for data in ({}, {"csrf_token": "wrong"}, {"csrf_token": ""}):
            r = console.client.post(url, data=data, follow_redirects=False)
            assert r.status_code == 403, (url, data, r.text)
    # nothing was created by the refused posts
    assert len(console.get("/console").context["page"].studies) == 1


def test_login_page_and_redirect_back(anon):
    r = anon.get("/console/studies/new", follow_redirects=False)
    target = r.headers["location"]
    page = anon.get(target)
    assert page.status_code == 200
    assert page.context["page"].next_url == "/console/studies/new"
    r = anon.post("/login", data={"username": "exp", "password": PASSWORD, "next":
                                  "/console/studies/new", "csrf_token": csrf_of(page.text)},
                  follow_redirects=False)
    assert r.status_code == 303
    assert r.headers["location"] == "/console/studies/new"
    assert anon.get("/console/studies/new").status_code == 200


def test_login_without_csrf_is_403(anon):
    anon.get("/login")
    r = anon.post("/login", data={"username": "exp", "password": PASSWORD},
                  follow_redirects=False)
    assert r.status_code == 403


def test_login_next_must_be_local(anon):
    page = anon.get("/login?next=//evil.example/x")
    assert page.context["page"].next_url == "/console"


def test_wrong_password_then_throttled(db_path):
    from fastapi.testclient import TestClient

    from studyapp.main import create_app

    lockout_s = 120.0
    app = create_app(make_settings(db_path, login_max_failures=3, login_lockout_s=lockout_s))
    add_console_accounts(app.state.database)
    with TestClient(app) as c:
        for _ in range(3):
            page = c.get("/login")
            r = c.post("/login", data={"username": "exp", "password": "nope-nope",
                                       "csrf_token": csrf_of(page.text)})
            assert r.status_code == 401
            assert "wrong username or password" in r.text
            assert r.context["page"].username == "exp"
        page = c.get("/login")
        r = c.post("/login", data={"username": "exp", "password": PASSWORD,
                                   "csrf_token": csrf_of(page.text)})
        assert r.status_code == 429
        assert "too many failed logins" in r.text
        # the lock lasts login_lockout_s from the last failure (a second ago at most)
        assert lockout_s - 5 < int(r.headers["Retry-After"]) <= lockout_s + 1


def test_logout_ends_the_session(console):
    r = console.post("/logout")
    assert r.status_code == 303
    assert console.client.get("/console", follow_redirects=False).status_code == 303


def test_observer_cannot_post(anon):
    obs = login(anon, "obs")
    assert obs.get("/console").status_code == 200
    r = obs.post("/console/studies", {"name": "x"})
    assert r.status_code == 403


def test_every_console_form_carries_the_token(console):
    study = console.create_paper_study()
    _, link = console.register(study)
    pages = [
        "/console", "/console/studies/new", study, f"{study}/edit", f"{study}/sessions/new",
        "/console/participants/1",
    ]
    session = None
    for _ in range(5):
        console.register(study)
    session = console.start_session(study)
    pages.append(session)
    for url in pages:
        html = console.get(url).text
        forms = re.findall(r'<form method="post".*?</form>', html, re.S)
        assert forms, url
        for f in forms:
            assert f'name="csrf_token" value="{console.csrf}"' in f, (url, f[:120])
