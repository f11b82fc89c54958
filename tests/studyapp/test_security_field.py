"""Field deployment: headers, body limit, id bound, error pages, no input echo, sessions,
throttling per account, proxies, Secure cookies, public_base_url, last admin."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
import uvicorn
from fastapi.testclient import TestClient
from sqlmodel import select

from crowdnav.commands.serve import uvicorn_options
from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.main import create_app
from studyapp.models import Experimenter, ExperimenterUpdate, LoginAttempt, Role
from studyapp.services import experimenters
from tests.factories import ACTOR, PASSWORD, make_experimenter, make_settings
from tests.servers import free_port


def test_security_headers_on_pages_and_api(client: TestClient) -> None:
    for url in ("/login", "/api/codebook"):
        h = client.get(url).headers
        assert "script-src 'self'" in h["content-security-policy"]
        assert "frame-ancestors 'none'" in h["content-security-policy"]
        assert h["x-frame-options"] == "DENY" and h["referrer-policy"] == "same-origin"


def test_body_over_the_limit_is_413(client: TestClient, settings: Settings) -> None:
    big = "x" * (settings.max_body_bytes + 1)
    r = client.post("/api/auth/login", json={"username": "a", "password": big})
    assert r.status_code == 413
    r = client.post("/api/p/sometoken/ratings", content=b"{" + b" " * settings.max_body_bytes,
                    headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_validation_errors_do_not_echo_the_input(admin_client: TestClient) -> None:
    secret = "do-not-echo-" + "y" * 300
    r = admin_client.post("/api/studies", json={"name": secret, "protocol": {}})
    assert r.status_code == 422
    assert "do-not-echo" not in r.text and r.json()["detail"][0]["loc"]


def test_huge_ids_answer_404_never_500(admin_client: TestClient) -> None:
    for url in ("/api/studies/9223372036854775808", "/api/participants/99999999999999999999",
                "/api/trials/9223372036854775807", "/console/studies/9223372036854775808"):
        r = admin_client.get(url)
        assert r.status_code == 404, (url, r.status_code)
    # an id in a body or query that fits 64 bits but not PostgreSQL's INTEGER column
    r = admin_client.post("/api/participants", json={
        "study_id": 2**40, "consent_version": "v1", "consent_given": True})
    assert r.status_code == 404, r.text
    assert admin_client.get(f"/api/trials/{2**40}").status_code == 404


def test_nul_characters_and_huge_pages_answer_422_or_a_page_never_500(
        admin_client: TestClient) -> None:
    """PostgreSQL text holds no NUL and its LIMIT/OFFSET are INTEGER: neither is a 500."""
    r = admin_client.get("/api/audit", params={"entity": "study\x00"})
    assert r.status_code in (200, 422) and (r.status_code == 200 or "NUL" in r.text), r.text
    r = admin_client.post("/api/auth/login", json={"username": "a\x00b", "password": "x" * 12})
    assert r.status_code in (401, 422), r.text
    r = admin_client.get("/api/audit", params={"limit": 2**40, "offset": 2**40})
    assert r.status_code == 200 and r.json() == []
    assert admin_client.get("/api/audit", params={"offset": -1}).status_code == 422


def test_console_errors_are_html_pages(admin_client: TestClient) -> None:
    r = admin_client.get("/console/studies/12345")
    assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
    assert 'id="error"' in r.text and "404" in r.text
    r = admin_client.get("/api/studies/12345")
    assert r.status_code == 404 and r.headers["content-type"] == "application/json"


def test_logout_ends_the_session_on_the_server(client: TestClient, admin: object) -> None:
    r = client.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
    cookie = client.cookies.get("crowdnav_session")
    assert cookie and client.get("/api/auth/me").status_code == 200
    client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    assert client.post("/api/auth/logout").status_code == 204
    client.cookies.set("crowdnav_session", cookie)  # a copy of the old cookie
    assert client.get("/api/auth/me").status_code == 401


def test_admin_lists_and_revokes_sessions(admin_client: TestClient, database: Database,
                                          app: object) -> None:
    with database.write() as s:
        make_experimenter(s, username="bob", role=Role.experimenter)
    with TestClient(app) as bob:  # type: ignore[arg-type]
        assert bob.post("/api/auth/login", json={"username": "bob", "password": PASSWORD}
                        ).status_code == 200
        assert bob.get("/api/studies").status_code == 200
        rows = admin_client.get("/api/auth/sessions").json()
        target = next(r for r in rows if r["username"] == "bob")
        assert "key_hash" not in target
        assert admin_client.post(f"/api/auth/sessions/{target['id']}/revoke").status_code == 204
        assert bob.get("/api/studies").status_code == 401
    left = [r["username"] for r in admin_client.get("/api/auth/sessions").json()]
    assert "bob" not in left and "alice" in left


def test_login_throttle_per_account_across_addresses(database: Database,
                                                     settings: Settings) -> None:
    cfg = settings.model_copy(update={"login_max_failures": 100,
                                      "login_account_max_failures": 3})
    with database.write() as s:
        make_experimenter(s, username="carol")
    for i in range(3):
        with database.write() as s:
            try:
                experimenters.authenticate(session=s, settings=cfg, username="carol",
                                           password="wrong", client_ip=f"10.0.0.{i}")
            except Exception as exc:
                assert getattr(exc, "status_code", None) == 401
    with database.write() as s:
        try:
            experimenters.authenticate(session=s, settings=cfg, username="carol",
                                       password=PASSWORD, client_ip="10.9.9.9")
            status = 200
        except Exception as exc:
            status = getattr(exc, "status_code", 0)
    assert status == 429


def _login_failure_ip(settings: Settings, forwarded: str) -> str:
    """Serve the app as ``crowdnav serve`` does (real uvicorn on 127.0.0.1), fail one login
    with ``X-Forwarded-For: forwarded``; the address the throttle recorded."""
    app = create_app(settings)
    with app.state.database.write() as s:
        make_experimenter(s, username="dave")
    options = uvicorn_options(settings) | {"host": "127.0.0.1", "port": free_port(),
                                           "log_level": "warning"}
    server = uvicorn.Server(uvicorn.Config(app, **options))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        while not server.started:
            assert thread.is_alive()
            time.sleep(0.01)
        r = httpx.post(f"http://127.0.0.1:{options['port']}/api/auth/login",
                       json={"username": "dave", "password": "nope"},
                       headers={"X-Forwarded-For": forwarded})
        assert r.status_code == 401
    finally:
        server.should_exit = True
        thread.join(timeout=10)
    with app.state.database.read() as s:
        return s.exec(select(LoginAttempt.client_ip)).one()


def test_forwarded_for_is_trusted_only_from_configured_proxies(tmp_path: Path,
                                                               db_path: Path) -> None:
    copy = tmp_path / "b" / "study.sqlite"
    copy.parent.mkdir()
    copy.write_bytes(db_path.read_bytes())
    assert _login_failure_ip(make_settings(db_path), "203.0.113.7") == "127.0.0.1"
    trusted = make_settings(copy, trusted_proxies=["127.0.0.1/32"])
    assert _login_failure_ip(trusted, "198.51.100.1, 203.0.113.7") == "203.0.113.7"


def test_cookie_is_secure_over_https(db_path: Path) -> None:
    for url, secure in (("https://study.example.org", True), ("http://10.0.0.5:8000", False)):
        app = create_app(make_settings(db_path, public_base_url=url))
        with TestClient(app) as c:
            with app.state.database.write() as s:
                if not s.get(Experimenter, 1):
                    make_experimenter(s)
            r = c.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
            assert r.status_code == 200
            assert ("secure" in r.headers["set-cookie"].lower()) is secure


def test_last_admin_cannot_be_demoted_or_deactivated(database: Database) -> None:
    with database.write() as s:
        admin = make_experimenter(s)
    for change in (ExperimenterUpdate(role=Role.observer), ExperimenterUpdate(active=False)):
        with database.write() as s:
            try:
                experimenters.update_experimenter(session=s, experimenter_id=admin.id or 0,
                                                  data=change, actor=ACTOR)
                status = 200
            except Exception as exc:
                status = getattr(exc, "status_code", 0)
        assert status == 409
    with database.write() as s:
        make_experimenter(s, username="second")
        experimenters.update_experimenter(session=s, experimenter_id=admin.id or 0,
                                          data=ExperimenterUpdate(role=Role.observer),
                                          actor=ACTOR)
