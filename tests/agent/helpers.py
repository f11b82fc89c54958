"""Helpers of the agent tests (servers, ports and polling come from :mod:`tests.servers`).

- ``RUN``: a valid run request; ``live_agent(settings)``: the agent app on a real uvicorn with
  an authenticated client.
- :class:`Receiver`: a tiny study-app stand-in for telemetry (a FastAPI app): it stores each
  (run, seq) once, in order, acknowledges ``acked_seq`` as the app does, answers 409 with
  ``expected_seq`` on a gap, answers 404 for the runs in ``unknown`` (runs the app does not
  know: an orphan run) and 422 for a batch with an event kind in ``bad_kinds`` (an app that
  does not know that kind yet), and can be told to refuse (503) everything.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import httpx
from fastapi import FastAPI, Header, Request
from fastapi.responses import JSONResponse

from planners.agent.app import create_agent_app
from planners.agent.backends import make_backend
from planners.agent.settings import AgentSettings
from tests.servers import free_port, serve, wait_for

__all__ = ["RUN", "TOKEN", "Receiver", "auth", "free_port", "live_agent", "serve", "wait_for"]

TOKEN = "robot-token-1"


RUN = {"trial_id": 3, "planner": "ped-linear", "scenario": "cross",
       "start_positions": [2, 0, 1], "seed": 4, "time_limit_s": 30.0}


@contextmanager
def live_agent(settings: AgentSettings) -> Iterator[tuple[httpx.Client, FastAPI]]:
    """The agent app (sim backend) on a real uvicorn; yields (client with the token, app)."""
    app = create_agent_app(settings, make_backend)
    with serve(app) as url, httpx.Client(base_url=url, headers=auth(), timeout=60) as client:
        yield client, app


@dataclass
class Receiver:
    """Telemetry receiver with the app's ingest rules (docs/robot-link.md)."""

    token: str = TOKEN
    refuse: bool = False
    unknown: set[str] = field(default_factory=set)
    bad_kinds: set[str] = field(default_factory=set)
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
            if run in self.unknown:
                return answer(404, {"detail": f"no run {run}"})
            for i, e in enumerate(body.get("events", [])):
                if e["kind"] in self.bad_kinds:
                    return answer(422, {"detail": [{"loc": ["body", "events", i, "kind"],
                                                    "msg": "unknown kind"}]})
            stored = self.batches.setdefault(run, [])
            acked = len(stored) - 1
            if seq > acked + 1:
                return answer(409, {"detail": "gap", "expected_seq": acked + 1})
            if seq == acked + 1:
                stored.append(body)
            return answer(200, {"acked_seq": len(stored) - 1})

        return app


def auth(token: str = TOKEN) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}
