"""The planner agent's HTTP API, app side (docs/robot-link.md): :class:`AgentClient` over
httpx (every answer that is not 2xx becomes :class:`AgentError` with the agent's status and
detail; no redirect is followed), the link's timing (:class:`LinkConfig`), and what the app
shows of an agent's answers: "test connection" (:func:`check_connection`) and the robot's
state take only the checked fields of a planner agent's ``/health`` and ``/status``
(:func:`agent_summary`), never a body (:func:`agent_failure`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import httpx
from pydantic import BaseModel, ValidationError
from pydantic import Field as PydField

from studyapp.errors import StudyAppError
from studyapp.models.robot import ConnectionCheck, RobotSettings


class AgentError(StudyAppError):
    """The agent refused or could not be reached: the agent's status (502 if unreachable;
    ``unreachable``: no answer at all, so the request may or may not have been carried out)."""

    def __init__(self, message: str, *, status_code: int = 502, unreachable: bool = False,
                 agent_status: int | None = None) -> None:
        super().__init__(message)
        self.status_code = status_code
        self.unreachable = unreachable
        self.agent_status = agent_status  # the HTTP status the agent answered, if it did


@dataclass(frozen=True)
class LinkConfig:
    """Timing of the link (app side): heartbeat period, how long failed heartbeats last
    before a live run counts as ``interrupted``, the HTTP timeout per agent call, and the
    longer one of ``POST /runs`` (the agent builds and warms up the planner before it answers:
    3.5 s for edge-mpc's first run, model loading included)."""

    heartbeat_interval_s: float = 0.25
    agent_lost_after_s: float = 3.0
    request_timeout_s: float = 3.0
    start_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if not 0 < self.heartbeat_interval_s < self.agent_lost_after_s:
            raise ValueError("need 0 < heartbeat_interval_s < agent_lost_after_s")
        if self.request_timeout_s <= 0 or self.start_timeout_s <= 0:
            raise ValueError("request_timeout_s and start_timeout_s must be > 0")


class AgentClient:
    """Synchronous client of one agent (``base_url``, bearer ``token``)."""

    def __init__(self, base_url: str, token: str, *, timeout_s: float = 3.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.base_url = base_url.rstrip("/")
        self._client = httpx.Client(base_url=self.base_url, timeout=timeout_s,
                                    headers={"Authorization": f"Bearer {token}"},
                                    transport=transport, follow_redirects=False)

    def __enter__(self) -> AgentClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self._client.close()

    def call(self, method: str, path: str, json: Any = None, *,
             auth: bool = True) -> dict[str, Any]:
        """One request; the JSON answer, or :class:`AgentError`."""
        headers = None if auth else {"Authorization": ""}
        try:
            r = self._client.request(method, path, json=json, headers=headers)
        except httpx.HTTPError as exc:
            raise AgentError(f"agent at {self.base_url} unreachable: {exc}",
                             unreachable=True) from exc
        if r.status_code >= 300:  # a redirect too: never followed
            try:
                answer = r.json()
            except ValueError:
                answer = None
            detail = answer.get("detail", r.text) if isinstance(answer, dict) else r.text
            raise AgentError(f"agent {method} {path}: {r.status_code} {detail}",
                             status_code=r.status_code if r.status_code < 500 else 502,
                             agent_status=r.status_code)
        try:
            body = r.json()
        except ValueError as exc:
            raise AgentError(f"agent {method} {path}: answer is not JSON") from exc
        return body if isinstance(body, dict) else {"value": body}


class _AgentHealth(BaseModel):
    """What "test connection" takes from ``GET /health``: a planner agent's answer or
    nothing."""

    ok: Literal[True]
    robot: str = PydField(pattern=r"^[A-Za-z0-9_.+-]{1,40}$")
    version: str = PydField(default="", pattern=r"^[A-Za-z0-9_.+-]{0,40}$")


class _AgentStatus(BaseModel):
    """What the app takes from ``GET /status`` (``paused_reason`` cut to 300 characters)."""

    state: Literal["idle", "running", "paused", "estopped"]
    estop: bool
    paused_reason: str | None = None
    spool_pending: int = 0


def agent_summary(kind: Literal["health", "status"], body: object) -> dict[str, Any] | None:
    """The fields the app shows of an agent's ``/health`` or ``/status`` answer, checked
    (:class:`_AgentHealth`, :class:`_AgentStatus`); None when ``body`` is not such an
    answer: nothing else of a body is ever shown."""
    try:
        if kind == "health":
            return _AgentHealth.model_validate(body).model_dump()
        status = _AgentStatus.model_validate(body)
    except ValidationError:
        return None
    out = status.model_dump()
    out["paused_reason"] = status.paused_reason[:300] if status.paused_reason else None
    return out


def agent_failure(exc: AgentError, method: str, path: str) -> str:
    """An agent error as "test connection" and the robot page show it: the reason without
    anything of the answer's body."""
    if exc.agent_status is not None:
        return f"agent {method} {path}: HTTP {exc.agent_status}" + (
            " (redirects are not followed)" if 300 <= exc.agent_status < 400 else "")
    return exc.message if exc.unreachable else f"agent {method} {path}: not a planner agent"


def check_connection(*, row: RobotSettings, config: LinkConfig) -> ConnectionCheck:
    """``GET /health`` (no token) and ``GET /status`` (with the token) of the study's agent:
    only http(s) to the configured agent URL, no redirect followed, and nothing of the
    answers shown but the checked fields of a planner agent's (:func:`agent_summary`)."""
    if not row.agent_url.startswith(("http://", "https://")):
        return ConnectionCheck(ok=False, error="the agent URL must start with http(s)://")
    with AgentClient(row.agent_url, row.token, timeout_s=config.request_timeout_s) as c:
        try:
            health = agent_summary("health", c.call("GET", "/health", auth=False))
        except AgentError as exc:
            return ConnectionCheck(ok=False, error=agent_failure(exc, "GET", "/health"))
        if health is None:
            return ConnectionCheck(ok=False, error="GET /health: not a planner agent's answer")
        try:
            status = agent_summary("status", c.call("GET", "/status"))
        except AgentError as exc:
            return ConnectionCheck(ok=False, health=health,
                                   error=agent_failure(exc, "GET", "/status"))
        if status is None:
            return ConnectionCheck(ok=False, health=health,
                                   error="GET /status: not a planner agent's answer")
    return ConnectionCheck(ok=True, health=health, status=status)
