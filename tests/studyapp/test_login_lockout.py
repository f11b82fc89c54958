"""Login throttling that a stranger cannot turn against the account's owners.

20 failed logins from 20 addresses (a phone on the study network) lock the account, but not
for the devices already signed in, nor for the right password from an address the account
signed in from before; an admin ends the lock early (console and JSON API, audited). Over a
real uvicorn on 127.0.0.1 behind a trusted proxy (``X-Forwarded-For`` names the address), on
SQLite and PostgreSQL.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi import FastAPI

from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.main import create_app
from studyapp.models import Experimenter, Role
from studyapp.services import audit
from tests.factories import PASSWORD, csrf_of, make_experimenter, make_settings
from tests.servers import serve

LAPTOP = "192.168.1.10"  # the admin's laptop: signs in before the attack
PHONES = [f"192.168.1.{100 + i}" for i in range(20)]  # 20 addresses, one failure each
FRESH = "192.168.1.250"  # never signed in from


@pytest.fixture
def proxied(db_url: str, tmp_path: Path) -> Settings:
    return make_settings(tmp_path / "unused.sqlite", db_url=db_url,
                         trusted_proxies=["127.0.0.1/32"])


@pytest.fixture
def app(proxied: Settings) -> FastAPI:
    return create_app(proxied)


@pytest.fixture
def base(app: FastAPI) -> Iterator[str]:
    with serve(app) as url:
        yield url


@pytest.fixture
def accounts(app: FastAPI) -> dict[str, Experimenter]:
    database: Database = app.state.database
    with database.write() as s:
        return {"admin": make_experimenter(s, username="admin"),
                "exp": make_experimenter(s, username="exp", role=Role.experimenter)}


def _client(base: str, ip: str) -> httpx.Client:
    return httpx.Client(base_url=base, headers={"X-Forwarded-For": ip}, timeout=30)


def _login(c: httpx.Client, username: str, password: str = PASSWORD) -> httpx.Response:
    r = c.post("/api/auth/login", json={"username": username, "password": password})
    if r.status_code == 200:
        c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return r


def _attack(base: str, username: str) -> None:
    for ip in PHONES:
        with _client(base, ip) as phone:
            assert _login(phone, username, "wrong-password").status_code == 401


def test_account_lock_spares_signed_in_devices_and_known_addresses(
        base: str, accounts: dict[str, Experimenter]) -> None:
    laptop = _client(base, LAPTOP)
    assert _login(laptop, "admin").status_code == 200  # signed in; LAPTOP is now known
    assert _login(_client(base, "192.168.1.11"), "exp").status_code == 200
    _attack(base, "admin")
    # the lock holds for strangers, even with the right password
    with _client(base, FRESH) as stranger:
        r = _login(stranger, "admin")
        assert r.status_code == 429 and int(r.headers["retry-after"]) > 800, r.text
    # the signed-in laptop keeps working and may even sign in again
    assert laptop.get("/api/auth/me").status_code == 200
    assert _login(laptop, "admin").status_code == 200
    # a new device at the known address: the right password gets in ...
    with _client(base, LAPTOP) as second:
        assert _login(second, "admin").status_code == 200
    # ... a wrong one is a 401 that counts: 5 of them lock that address too
    with _client(base, LAPTOP) as third:
        for _ in range(5):
            assert _login(third, "admin", "wrong-password").status_code == 401
        assert _login(third, "admin").status_code == 429
    # other accounts are not touched
    with _client(base, FRESH) as other:
        assert _login(other, "exp").status_code == 200
    laptop.close()


def test_admin_unlocks_in_the_console_audited(
        base: str, app: FastAPI, accounts: dict[str, Experimenter]) -> None:
    _attack(base, "exp")
    with _client(base, FRESH) as stranger:
        assert _login(stranger, "exp").status_code == 429
    admin = _client(base, LAPTOP)
    r = admin.get("/login")
    r = admin.post("/login", data={"username": "admin", "password": PASSWORD,
                                   "csrf_token": csrf_of(r.text), "next": "/console/accounts"})
    assert r.status_code == 303, r.text
    page = admin.get("/console/accounts").text
    exp_id = accounts["exp"].id
    assert f'action="/console/accounts/{exp_id}/unlock"' in page
    assert "login locked (15 min)" in page and "20 failed logins" in page
    r = admin.post(f"/console/accounts/{exp_id}/unlock", data={"csrf_token": csrf_of(page)})
    assert r.status_code == 303 and r.headers["location"] == "/console/accounts"
    assert f"/console/accounts/{exp_id}/unlock" not in admin.get("/console/accounts").text
    with _client(base, FRESH) as stranger:
        assert _login(stranger, "exp").status_code == 200
    with app.state.database.read() as s:
        rows = audit.list_entries(session=s, entity="experimenter", entity_id=str(exp_id))
    unlock = [e for e in rows if e.field == "login_failures"]
    assert len(unlock) == 1 and unlock[0].actor == "experimenter:admin"
    assert (unlock[0].old, unlock[0].new) == ("20", "0")
    admin.close()


def test_unlock_over_the_json_api_is_for_admins(
        base: str, app: FastAPI, accounts: dict[str, Experimenter]) -> None:
    with app.state.database.write() as s:
        make_experimenter(s, username="root")
    root = _client(base, "192.168.1.12")
    exp = _client(base, "192.168.1.11")
    assert _login(root, "root").status_code == 200 and _login(exp, "exp").status_code == 200
    _attack(base, "admin")
    with _client(base, LAPTOP) as laptop:  # never signed in from before the attack
        assert _login(laptop, "admin").status_code == 429
    admin_id = accounts["admin"].id
    assert exp.post(f"/api/experimenters/{admin_id}/unlock").status_code == 403
    r = root.post(f"/api/experimenters/{admin_id}/unlock")
    assert r.status_code == 200 and r.json() == {"cleared": 20}, r.text
    with _client(base, LAPTOP) as laptop:
        assert _login(laptop, "admin").status_code == 200
    assert root.post("/api/experimenters/999/unlock").status_code == 404
    r = root.post("/api/experimenters/0/unlock")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["path", "experimenter_id"]
    root.close()
    exp.close()
