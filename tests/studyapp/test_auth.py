"""Passwords, login throttling, cookie flags, CSRF on JSON writes, role checks."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.core.security import hash_password, verify_password
from studyapp.errors import LoginLocked, Unauthorized
from studyapp.main import create_app
from studyapp.models import Role, paper_protocol
from studyapp.services import experimenters
from tests.factories import PASSWORD, make_experimenter, make_settings

PROTO = paper_protocol().model_dump(mode="json")


def test_argon2_hash_roundtrip() -> None:
    h = hash_password("s3cret-pass")
    assert h.startswith("$argon2id$") and verify_password(h, "s3cret-pass")
    assert not verify_password(h, "wrong") and not verify_password(None, "s3cret-pass")


def test_throttling_locks_user_and_ip_for_a_while(database: Database, db_path: Path) -> None:
    settings = make_settings(db_path, login_max_failures=3, login_window_s=60,
                             login_lockout_s=300)
    t0 = dt.datetime(2026, 5, 4, 10, 0, tzinfo=dt.UTC)
    with database.write() as s:
        make_experimenter(s, username="bob")

        def login(pw: str, at_s: float, ip: str = "10.0.0.1") -> object:
            return experimenters.authenticate(session=s, settings=settings, username="bob",
                                              password=pw, client_ip=ip,
                                              now=t0 + dt.timedelta(seconds=at_s))

        for i in range(3):
            with pytest.raises(Unauthorized):
                login("wrong", i * 10)
        with pytest.raises(LoginLocked) as err:
            login(PASSWORD, 25)  # the right password is refused while locked
        assert err.value.retry_after_s == pytest.approx(295)  # 300 s after the 3rd (t=20)
        assert login(PASSWORD, 25, ip="10.0.0.2").username == "bob"  # other address is fine
        assert login(PASSWORD, 20 + 301).username == "bob"  # lock over
        # failures spread wider than the window do not lock
        for at in (1000, 1070, 1140):
            with pytest.raises(Unauthorized):
                login("wrong", at)
        assert login(PASSWORD, 1141).username == "bob"


def test_login_cookie_and_csrf(client: TestClient, database: Database) -> None:
    with database.write() as s:
        make_experimenter(s)
    assert client.get("/api/studies").status_code == 401
    r = client.post("/api/auth/login", json={"username": "alice", "password": "nope-nope"})
    assert r.status_code == 401
    r = client.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
    assert r.status_code == 200
    cookie = r.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=lax" in cookie and "secure" not in cookie
    assert client.get("/api/studies").status_code == 200
    # a cookie-authenticated write without the CSRF header is refused
    r = client.post("/api/studies", json={"name": "S", "protocol": PROTO})
    assert r.status_code == 403
    r = client.post("/api/studies", json={"name": "S", "protocol": PROTO},
                    headers={"X-CSRF-Token": client.get("/api/auth/me").json()["csrf_token"]})
    assert r.status_code == 201
    client.post("/api/auth/logout", headers={"X-CSRF-Token": "x"})
    assert client.get("/api/studies").status_code == 401


def test_https_only_sets_secure_cookie(db_path: Path, database: Database) -> None:
    with database.write() as s:
        make_experimenter(s)
    app = create_app(make_settings(db_path, https_only=True))
    with TestClient(app, base_url="https://testserver") as c:
        r = c.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
        assert "secure" in r.headers["set-cookie"].lower()


def test_too_many_failures_is_429_with_retry_after(db_path: Path, database: Database) -> None:
    with database.write() as s:
        make_experimenter(s)
    lockout_s = 90.0
    app = create_app(make_settings(db_path, login_max_failures=2, login_lockout_s=lockout_s))
    with TestClient(app) as c:
        for _ in range(2):
            assert c.post("/api/auth/login", json={"username": "alice",
                                                   "password": "bad-pass"}).status_code == 401
        r = c.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
        assert r.status_code == 429
        # locked for login_lockout_s after the last failure (a second ago at most)
        assert lockout_s - 5 < int(r.headers["retry-after"]) <= lockout_s + 1


@pytest.mark.parametrize(("role", "can_write", "can_admin"),
                         [(Role.admin, True, True), (Role.experimenter, True, False),
                          (Role.observer, False, False)])
def test_roles(client: TestClient, database: Database, role: Role, can_write: bool,
               can_admin: bool) -> None:
    with database.write() as s:
        make_experimenter(s, username="u1", role=role)
    r = client.post("/api/auth/login", json={"username": "u1", "password": PASSWORD})
    client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    assert client.get("/api/studies").status_code == 200
    r = client.post("/api/studies", json={"name": "S", "protocol": PROTO})
    assert r.status_code == (201 if can_write else 403)
    r = client.get("/api/experimenters")
    assert r.status_code == (200 if can_admin else 403)
