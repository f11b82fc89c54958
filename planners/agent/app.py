"""The agent's HTTP API (FastAPI): ``create_agent_app(settings, backend_factory)``.

Routes and bodies are those of ``docs/robot-link.md``. Every route but ``GET /health`` needs
``Authorization: Bearer <token>`` (compared in constant time; 401 otherwise). Domain errors map
to HTTP: :class:`RunConflictError` 409, :class:`RunNotFoundError` 404,
:class:`RequestFieldError` 422 with ``loc`` naming the field, as FastAPI's own validation
errors do. The backend, the telemetry spool and its sender live for the app's lifespan; at
shutdown a live run is stopped (zero velocity) and unsent batches stay in the spool.
"""

from __future__ import annotations

import secrets
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, HTTPException, Request, status
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, Field, field_validator

from planners.agent.backends.base import RobotBackend, RunSetup
from planners.agent.field import FIELD
from planners.agent.planning import registered_name, resolve_planner
from planners.agent.runner import Agent
from planners.agent.settings import AgentSettings
from planners.agent.spool import TelemetrySender, TelemetrySpool
from planners.errors import ConfigError, RequestFieldError, RunConflictError, RunNotFoundError

__all__ = ["BackendFactory", "RunRequest", "create_agent_app", "start_run_from_request"]

VERSION = "1"
BackendFactory = Callable[[AgentSettings], RobotBackend]


class RunRequest(BaseModel):
    """``POST /runs`` (docs/robot-link.md); ``robot_start`` and ``goal`` default to the field's.

    ``goal`` and ``robot_start`` are checked against the agent's ``settings.field`` when the run
    starts (:func:`start_run_from_request`); a ``ros2`` robot starts where ``/odom`` says, so
    its ``robot_start`` is ignored."""

    trial_id: int | None = None
    planner: str
    scenario: Literal["cross", "flow"] = "cross"
    start_positions: list[int] = Field(default_factory=lambda: [0, 1, 2])
    goal: tuple[float, float] | None = None
    robot_start: tuple[float, float, float] | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    seed: int = 0
    time_limit_s: float = Field(60.0, gt=0, le=3600)
    telemetry_url: str | None = None
    perception: Literal["lidar", "tracked"] | None = None

    @field_validator("planner")
    @classmethod
    def _known_planner(cls, v: str) -> str:
        try:
            registered_name(v)
        except RequestFieldError as exc:
            raise ValueError(str(exc)) from None
        return v

    @field_validator("telemetry_url")
    @classmethod
    def _http_url(cls, v: str | None) -> str | None:
        if v is not None and not v.startswith(("http://", "https://")):
            raise ValueError("telemetry_url must be an http:// or https:// URL")
        return v


class RunCreated(BaseModel):
    run_id: str


class Heartbeat(BaseModel):
    """``POST /heartbeat``: the app's clock (unused) and, optionally, the run it keeps alive."""

    t_s: float | None = None
    run_id: str | None = Field(None, min_length=1, max_length=64)


_bearer = HTTPBearer(auto_error=False)


def require_token(
    request: Request,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """401 unless the bearer token is the agent's (constant-time comparison)."""
    given = creds.credentials.encode() if creds is not None else b""
    if not secrets.compare_digest(given, request.app.state.token):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong or missing robot token",
                            headers={"WWW-Authenticate": "Bearer"})


def agent_of(request: Request) -> Agent:
    return request.app.state.agent  # type: ignore[no-any-return]


AgentDep = Annotated[Agent, Depends(agent_of)]


def start_run_from_request(agent: Agent, body: RunRequest) -> str:
    """Check ``body`` against the field and the registry, build the planner, start the run.

    Raises RequestFieldError (422) naming the field, RunConflictError (409).
    """
    try:
        FIELD.check_start_positions(body.scenario, body.start_positions)
    except ConfigError as exc:
        raise RequestFieldError("start_positions", str(exc)) from None
    check_in_field(agent.settings, body, robot=agent.backend.name)
    onboard, planner = resolve_planner(
        body.planner, perception=body.perception, params=body.params, settings=agent.settings,
        robot=agent.backend.name,
    )
    setup = RunSetup(
        scenario=body.scenario, start_positions=tuple(body.start_positions),
        robot_start=body.robot_start or FIELD.robot_start, goal_m=body.goal or FIELD.goal_m,
        seed=body.seed, dt_s=agent.settings.dt_s,
    )
    return agent.start_run(onboard=onboard, planner=planner, setup=setup,
                           trial_id=body.trial_id, time_limit_s=body.time_limit_s,
                           telemetry_url=body.telemetry_url)


def check_in_field(settings: AgentSettings, body: RunRequest, *, robot: str) -> None:
    """RequestFieldError (422) naming ``goal`` (given or the layout's default) or
    ``robot_start`` (not for ``ros2``: its start is ``/odom``'s) outside ``settings.field``."""
    x0, y0, x1, y1 = settings.field
    box = f"the field [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m"
    goal = body.goal or FIELD.goal_m
    if not settings.field_contains(goal):
        what = "goal" if body.goal is not None else "the default goal"
        raise RequestFieldError("goal", f"{what} {list(goal)} is outside {box}")
    if robot != "ros2" and body.robot_start is not None and not settings.field_contains(
            body.robot_start[:2]):
        raise RequestFieldError("robot_start",
                                f"robot_start {list(body.robot_start[:2])} is outside {box}")


def _field_error(field: str, message: str) -> JSONResponse:
    return JSONResponse(
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        content={"detail": [{"loc": ["body", field], "msg": message, "type": "value_error"}]},
    )


def create_agent_app(settings: AgentSettings, backend_factory: BackendFactory) -> FastAPI:
    """The agent app for ``settings``; ``backend_factory(settings)`` builds the robot backend
    when the app starts (``app.state.agent`` is the :class:`Agent` while it runs)."""
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        live = None
        if settings.foxglove_port:  # the live trial for Foxglove (docs/agent.md, "Foxglove")
            from planners.agent.foxglove_live import FoxgloveLive

            live = FoxgloveLive(host=settings.host, port=settings.foxglove_port).start()
        app.state.foxglove = live
        backend = backend_factory(settings)
        spool = TelemetrySpool(settings.spool_path)
        sender = TelemetrySender(spool, settings.token.get_secret_value(),
                                 timeout_s=settings.telemetry_timeout_s,
                                 retry_max_s=settings.retry_max_s)
        sender.start()
        app.state.agent = Agent(settings, backend, spool, sender,
                                listeners=[live] if live is not None else [])
        try:
            yield
        finally:
            app.state.agent.shutdown()
            if live is not None:
                live.stop()
            sender.stop()
            spool.close()
            backend.close()

    app = FastAPI(title="crowdnav planner agent", version=VERSION, lifespan=lifespan)
    app.state.token = settings.token.get_secret_value().encode()
    auth = [Depends(require_token)]

    @app.exception_handler(RunConflictError)
    async def _conflict(request: Request, exc: RunConflictError) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    @app.exception_handler(RunNotFoundError)
    async def _not_found(request: Request, exc: RunNotFoundError) -> JSONResponse:
        return JSONResponse(status_code=404, content={"detail": str(exc)})

    @app.exception_handler(RequestFieldError)
    async def _bad_field(request: Request, exc: RequestFieldError) -> JSONResponse:
        return _field_error(exc.field, str(exc))

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"ok": True, "robot": settings.robot, "version": VERSION}

    @app.get("/status", dependencies=auth)
    def get_status(agent: AgentDep) -> dict[str, Any]:
        return agent.status()

    @app.post("/runs", status_code=201, dependencies=auth)
    def start_run(body: RunRequest, agent: AgentDep) -> RunCreated:
        return RunCreated(run_id=start_run_from_request(agent, body))

    @app.get("/runs/{run_id}", dependencies=auth)
    def get_run(run_id: str, agent: AgentDep) -> dict[str, Any]:
        return agent.run_status(run_id)

    @app.post("/runs/{run_id}/stop", dependencies=auth)
    def stop_run(run_id: str, agent: AgentDep) -> dict[str, Any]:
        return agent.stop_run(run_id)

    @app.post("/runs/{run_id}/resume", dependencies=auth)
    def resume_run(run_id: str, agent: AgentDep) -> dict[str, Any]:
        return agent.resume(run_id)

    # e-stop and heartbeat are plain functions (FastAPI runs them in its thread pool): they take
    # the agent's lock, which the control loop holds while it commands the robot; waiting for
    # it must not block the event loop.
    @app.post("/estop", dependencies=auth)
    def estop(agent: AgentDep) -> dict[str, Any]:
        agent.estop()  # zero velocity before this answers
        return {"estop": True}

    @app.post("/estop/reset", dependencies=auth)
    def estop_reset(agent: AgentDep) -> dict[str, Any]:
        agent.estop_reset()
        return {"estop": False}

    @app.post("/heartbeat", dependencies=auth)
    def heartbeat(agent: AgentDep, body: Heartbeat | None = None) -> dict[str, Any]:
        """``{"ok": true, "run": {"run_id", "known", "state"} | null}`` (``run`` when the body
        names one: ``known`` false for a run this agent process never started, e.g. after a
        restart)."""
        return {"ok": True, "run": agent.heartbeat(body.run_id if body is not None else None)}

    return app
