"""Helpers of the agent tests: real uvicorn servers on 127.0.0.1 in threads.

- ``serve(app)``: a context manager that runs ``app`` under uvicorn on a socket bound to a free
  port of 127.0.0.1 and yields its base URL.
- :class:`Receiver`: a tiny study-app stand-in for telemetry (a FastAPI app): it stores each
  (run, seq) once, in order, acknowledges ``acked_seq`` as the app does, answers 409 with
  ``expected_seq`` on a gap, and can be told to refuse (503) everything.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import uvicorn
from fastapi import FastAPI, Header, Request
from fastapi.responses import JSONResponse

TOKEN = "robot-token-1"


@contextmanager
def serve(app: FastAPI, port: int = 0) -> Iterator[str]:
    """Run ``app`` under a real uvicorn on 127.0.0.1 (lifespan on; a free port unless
    ``port``); yields the base URL."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.01)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        sock.close()


@dataclass
class Receiver:
    """Telemetry receiver with the app's ingest rules (docs/robot-link.md)."""

    token: str = TOKEN
    refuse: bool = False
    batches: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    posts: list[tuple[str, int, int]] = field(default_factory=list)  # (run, seq, status)

    def samples(self, run_id: str) -> list[dict[str, Any]]:
        return [s for b in self.batches.get(run_id, []) for s in b["samples"]]

    def events(self, run_id: str) -> list[dict[str, Any]]:
        return [e for b in self.batches.get(run_id, []) for e in b["events"]]

    def app(self) -> FastAPI:
        app = FastAPI()

        @app.post("/api/robot/telemetry")
        async def telemetry(request: Request,
                            authorization: str = Header(default="")) -> JSONResponse:
            body = await request.json()
            run, seq = body["run_id"], int(body["seq"])

            def answer(code: int, content: dict[str, Any]) -> JSONResponse:
                self.posts.append((run, seq, code))
                return JSONResponse(status_code=code, content=content)

            if authorization != f"Bearer {self.token}":
                return answer(401, {"detail": "token"})
            if self.refuse:
                return answer(503, {"detail": "refusing"})
            stored = self.batches.setdefault(run, [])
            acked = len(stored) - 1
            if seq > acked + 1:
                return answer(409, {"detail": "gap", "expected_seq": acked + 1})
            if seq == acked + 1:
                stored.append(body)
            return answer(200, {"acked_seq": len(stored) - 1})

        return app


def free_port() -> int:
    """A port of 127.0.0.1 that nothing listens on (now)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def auth(token: str = TOKEN) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def wait_for(predicate, timeout_s: float = 30.0, every_s: float = 0.02) -> bool:
    """Poll ``predicate()`` until true or ``timeout_s``; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(every_s)
    return bool(predicate())
