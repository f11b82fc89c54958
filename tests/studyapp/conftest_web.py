"""Fixtures and helpers for the HTML tests (console, rating form).

Import the fixtures you use into a test module (``from tests.studyapp.conftest_web import
console, web_app``): each test builds its own app on a fresh, migrated SQLite file.
"""

from __future__ import annotations

import re
import sqlite3
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from studyapp.core.config import Settings
from studyapp.main import create_app
from studyapp.models import ExperimenterCreate, Role
from studyapp.services.experimenters import create_experimenter

PASSWORD = "correct horse battery"
CSRF_RE = re.compile(r'name="csrf_token" value="([^"]+)"')


def web_settings(tmp_path: Path, **overrides: object) -> Settings:
    values: dict[str, object] = dict(
        db_url=f"sqlite:///{tmp_path / 'web.sqlite'}",
        auto_migrate=True,
        secret_key="test-secret-key-0123456789abcdef",
        consent_version="v1",
    )
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


_TEMPLATE: dict[str, Path] = {}


def _template_db(base: Path) -> Path:
    """A migrated database with the test accounts, built once per test run (migrating and
    argon2-hashing for every test would cost seconds each)."""
    if "path" not in _TEMPLATE:
        base.mkdir(parents=True, exist_ok=True)
        app = create_app(web_settings(base))
        with app.state.db.write() as s:
            for name, role in (("exp", Role.experimenter), ("obs", Role.observer)):
                create_experimenter(
                    db=s, data=ExperimenterCreate(username=name, password=PASSWORD, role=role),
                    actor="test",
                )
        app.state.db.dispose()
        _TEMPLATE["path"] = base / "web.sqlite"
    return _TEMPLATE["path"]


def copy_template_db(dest: Path) -> None:
    """Copy the template database to ``dest`` (sqlite backup: WAL content included)."""
    src = sqlite3.connect(_template_db(Path(tempfile.mkdtemp(prefix="crowdnav-web-"))))
    dst = sqlite3.connect(dest)
    with dst:
        src.backup(dst)
    src.close()
    dst.close()


def make_web_app(tmp_path: Path, **overrides: object) -> FastAPI:
    """An app on its own migrated SQLite file (a copy of the template) with accounts ``exp``
    (experimenter) and ``obs`` (observer), both with password :data:`PASSWORD`."""
    copy_template_db(tmp_path / "web.sqlite")
    return create_app(web_settings(tmp_path, **overrides))


def csrf_of(html: str) -> str:
    m = CSRF_RE.search(html)
    assert m, "page has no csrf_token field"
    return m.group(1)


@dataclass
class Console:
    """A logged-in test client with the session's CSRF token."""

    client: TestClient
    csrf: str

    def post(self, url: str, data: dict[str, str] | None = None, **kw):
        return self.client.post(url, data={"csrf_token": self.csrf, **(data or {})},
                                follow_redirects=False, **kw)

    def get(self, url: str, **kw):
        return self.client.get(url, **kw)

    # ---- the paper's study, step by step
    def create_paper_study(self, name: str = "Field study") -> str:
        r = self.post("/console/studies", PAPER_FORM | {"name": name})
        assert r.status_code == 303, r.text
        return r.headers["location"]

    def register(self, study_url: str) -> tuple[str, str]:
        """Register one participant; returns (participant page URL, rating link path)."""
        r = self.post(f"{study_url}/participants", {"consent_version": "v1",
                                                   "consent_given": "yes"})
        assert r.status_code == 200, r.text
        link = re.search(r'id="rating-link" class="code" href="[^"]*?(/r/[\w-]+)"', r.text)
        assert link, "no rating link after registration"
        page = r.context["page"]
        return f"/console/participants/{page.participant_id}", link.group(1)

    def start_session(self, study_url: str) -> str:
        r = self.get(f"{study_url}/sessions/new")
        page = r.context["page"]
        groups = {
            f"group_{pid}": str(i // page.group_size)
            for i, (pid, _code) in enumerate(page.participants[: page.n_groups * page.group_size])
        }
        r = self.post(f"{study_url}/sessions", {"session_date": "2026-12-13", **groups})
        assert r.status_code == 303, r.text
        return r.headers["location"]

    def mark_all(self, session_url: str, status: str = "completed") -> None:
        page = self.get(session_url).context["page"]
        for row in page.rows:
            r = self.post(f"/console/trials/{row.trial_id}/mark",
                          {"status": status, "notes": f"trial {row.seq + 1}"})
            assert r.status_code == 303, r.text


PAPER_FORM = {
    "name": "Field study",
    "description": "",
    "scenarios": "cross, flow",
    "conditions": "edge-mpc, crowdattn-rl",
    "trials_per_block": "3",
    "n_groups": "3",
    "group_size": "2",
    "counterbalancing": "paper",
    "flip": "between_sessions",
    "seed": "7",
}


def login(client: TestClient, username: str = "exp", password: str = PASSWORD) -> Console:
    r = client.get("/login")
    r = client.post("/login", data={"username": username, "password": password,
                                    "csrf_token": csrf_of(r.text), "next": "/console"},
                    follow_redirects=False)
    assert r.status_code == 303, r.text
    return Console(client=client, csrf=csrf_of(client.get("/console").text))


@pytest.fixture
def web_app(tmp_path: Path) -> FastAPI:
    return make_web_app(tmp_path)


@pytest.fixture
def anon(web_app: FastAPI) -> Iterator[TestClient]:
    with TestClient(web_app) as c:
        yield c


@pytest.fixture
def console(anon: TestClient) -> Console:
    return login(anon)


def rate_block(client: TestClient, token_path: str, block_id: int, values: dict[str, int],
               cid: str) -> None:
    """Submit one rating screen the way rating.js does (one POST per item)."""
    token = token_path.rsplit("/", 1)[1]
    for item, value in values.items():
        r = client.post(f"/api/p/{token}/ratings", json={
            "block_id": block_id, "item": item, "value": value,
            "client_submission_id": f"{cid}:{item}",
        })
        assert r.status_code == 200, r.text
