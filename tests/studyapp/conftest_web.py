"""Fixtures and helpers for the HTML tests (console, rating form).

Built on the backend's fixtures (tests/studyapp/conftest.py: ``app``, ``database``,
``client``, ``live_server``; tests/factories.py), so every test gets its own app on a fresh
migrated SQLite file. Import what you use into the test module (``from
tests.studyapp.conftest_web import console, web_accounts``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pytest
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.models import Role
from tests.factories import PASSWORD, make_experimenter

__all__ = ["PASSWORD"]

CSRF_RE = re.compile(r'name="csrf_token" value="([^"]+)"')


def add_console_accounts(database: Database) -> None:
    """Accounts ``exp`` (experimenter) and ``obs`` (observer), password :data:`PASSWORD`."""
    with database.write() as s:
        make_experimenter(s, username="exp", role=Role.experimenter)
        make_experimenter(s, username="obs", role=Role.observer)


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
def web_accounts(database: Database) -> None:
    add_console_accounts(database)


@pytest.fixture
def anon(client: TestClient, web_accounts: None) -> TestClient:
    """A client without a login (the accounts exist)."""
    return client


@pytest.fixture
def console(anon: TestClient) -> Console:
    """A client logged in to the console as ``exp``."""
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
