"""Request body limits (:class:`studyapp.core.middleware.GuardMiddleware`), over a real
uvicorn on 127.0.0.1: a body over the limit is 413 whether it announces its length
(``Content-Length``) or streams in chunks (``Transfer-Encoding: chunked``), on JSON, form and
upload routes alike; only the robot's own upload routes (the agent's telemetry, bag imports)
get the larger ``robot_max_body_bytes``."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi import FastAPI

from studyapp.core.config import Settings
from studyapp.core.middleware import robot_body_route
from studyapp.main import create_app
from tests.factories import make_settings
from tests.servers import serve

LIMIT = 4096
ROBOT_LIMIT = 64 * 1024


@pytest.fixture
def small_limits(db_url: str, tmp_path: Path) -> Settings:
    return make_settings(tmp_path / "unused.sqlite", db_url=db_url, max_body_bytes=LIMIT,
                         robot_max_body_bytes=ROBOT_LIMIT)


@pytest.fixture
def base_url(small_limits: Settings) -> Iterator[str]:
    app: FastAPI = create_app(small_limits)
    with serve(app) as url:
        yield url


def _chunks(total: int, piece: int = 1000) -> Iterator[bytes]:
    yield b'{"x": "'
    sent = 7
    while sent < total:
        n = min(piece, total - sent)
        yield b"y" * n
        sent += n


def _post(url: str, *, size: int, chunked: bool,
          content_type: str = "application/json") -> httpx.Response:
    headers = {"content-type": content_type}
    body: bytes | Iterator[bytes] = b"".join(_chunks(size)) if not chunked else _chunks(size)
    with httpx.Client(timeout=30) as c:
        r = c.post(url, content=body, headers=headers)
    return r


#: routes that read their body (a JSON model or a form); one that never reads it (a redirect
#: to the login page, a route without a body) answers as it would, the body left unread
ROUTES = ["/api/p/sometoken/ratings", "/api/auth/login", "/api/participants", "/login"]


@pytest.mark.parametrize("chunked", [False, True], ids=["content-length", "chunked"])
@pytest.mark.parametrize("path", ROUTES)
def test_over_the_limit_is_413_however_the_body_comes(base_url: str, path: str,
                                                      chunked: bool) -> None:
    ctype = ("application/x-www-form-urlencoded" if not path.startswith("/api")
             else "application/json")
    r = _post(base_url + path, size=LIMIT + 500, chunked=chunked, content_type=ctype)
    assert r.status_code == 413, (path, r.status_code, r.text[:200])
    assert str(LIMIT) in r.text
    # just under the limit: the route's own answer (not 413)
    r = _post(base_url + path, size=LIMIT - 100, chunked=chunked, content_type=ctype)
    assert r.status_code != 413, (path, r.text[:200])


@pytest.mark.parametrize("chunked", [False, True], ids=["content-length", "chunked"])
def test_only_robot_routes_get_the_robot_limit(base_url: str, chunked: bool) -> None:
    size = LIMIT * 4  # over the app's limit, under the robot's
    # the robot's own upload routes read it (then answer 401/403/404/422 of their own)
    for path in ("/api/robot/telemetry", "/api/trials/1/bag", "/console/sessions/1/robot/bag"):
        r = _post(base_url + path, size=size, chunked=chunked)
        assert r.status_code != 413, (path, r.status_code)
    # anything else ending in /bag (or naming robot) gets the app's limit: by its
    # Content-Length before routing (a chunked body is only counted where a route reads it)
    for path in ("/api/runs/1/bag", "/api/studies/1/bag", "/console/bag", "/api/trials/1/bagx",
                 "/api/trials/x/bag", "/api/studies/1/robot", "/api/studies/1/robot/check"):
        r = _post(base_url + path, size=size, chunked=False)
        assert r.status_code == 413, (path, r.status_code)
    # over the robot's limit: 413 on its routes too (a chunked body without a robot token is
    # never read: telemetry checks the token first, 401)
    r = _post(base_url + "/api/robot/telemetry", size=ROBOT_LIMIT + 10, chunked=chunked)
    assert r.status_code == (401 if chunked else 413)


def test_robot_body_routes() -> None:
    assert robot_body_route("POST", "/api/robot/telemetry")
    assert robot_body_route("POST", "/api/trials/12/bag")
    assert robot_body_route("POST", "/console/sessions/3/robot/bag")
    assert not robot_body_route("GET", "/api/runs/1/bag")
    assert not robot_body_route("POST", "/api/runs/1/bag")
    assert not robot_body_route("POST", "/api/trials/1/bag/x")
    assert not robot_body_route("POST", "/x/api/robot/telemetry")
