"""``public_base_url``: participant links, their QR codes and the robot's telemetry address."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from starlette.requests import Request

from studyapp.api.routes.robot import telemetry_url
from studyapp.core.config import Settings
from studyapp.main import create_app
from studyapp.web import pages, views
from tests.factories import Console, add_console_accounts, login

PUBLIC = "http://study.lab.example:8080/crowd"


@pytest.fixture
def public_console(settings: Settings) -> Iterator[Console]:
    """The console of an app (same database) whose ``public_base_url`` is :data:`PUBLIC`."""
    app = create_app(settings.model_copy(update={"public_base_url": PUBLIC}))
    add_console_accounts(app.state.database)
    with TestClient(app) as client:
        yield login(client)


def _request(app: object) -> Request:
    return Request({"type": "http", "app": app, "scheme": "http", "method": "GET",
                    "server": ("10.0.0.5", 8000), "path": "/", "root_path": "",
                    "headers": [], "query_string": b""})


def test_participant_link_and_qr_use_the_public_address(public_console: Console) -> None:
    study = public_console.create_paper_study()
    r = public_console.post(f"{study}/participants", {"consent_version": "v1",
                                                      "consent_given": "yes"})
    page = public_console.get(r.headers["location"]).context["page"]
    assert isinstance(page, pages.ParticipantPage) and page.rating_url
    base, token = page.rating_url.rsplit("/r/", 1)
    assert base == PUBLIC and len(token) >= 43
    assert page.qr_svg == views.qr_svg(f"{PUBLIC}/r/{token}")
    assert page.qr_svg != views.qr_svg(f"http://testserver/r/{token}")
    # the app itself still answers the link's path
    assert public_console.client.get(f"/r/{token}").status_code == 200


def test_telemetry_url_public_when_set_else_the_request_address(settings: Settings) -> None:
    public = create_app(settings.model_copy(update={"public_base_url": PUBLIC + "/"}))
    plain = create_app(settings)
    assert telemetry_url(_request(public)) == f"{PUBLIC}/api/robot/telemetry"
    assert telemetry_url(_request(plain)) == "http://10.0.0.5:8000/api/robot/telemetry"
