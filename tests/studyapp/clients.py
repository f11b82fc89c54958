"""Test clients of the JSON API logged in as a given account."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.testclient import TestClient

from tests.factories import PASSWORD


def api_client(app: FastAPI, username: str, password: str = PASSWORD) -> TestClient:
    """A new client of ``app`` logged in as ``username``, the CSRF header set for writes."""
    c = TestClient(app)
    r = c.post("/api/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return c
