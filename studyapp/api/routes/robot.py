"""Robot link (JSON): study robot settings, runs through the agent, telemetry from the agent,
trial logs (CSV, ROS 2 bag) and metrics. Contract: docs/robot-link.md."""

from __future__ import annotations

from typing import Annotated, Literal, get_args

import anyio.to_thread
from fastapi import APIRouter, FastAPI, Query, Request, Response, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.convertors import Convertor, register_url_convertor

from studyapp import bags
from studyapp.api.deps import (
    DatabaseDep,
    Reader,
    SessionDep,
    SettingsDep,
    Writer,
    actor_of,
    public_url,
)
from studyapp.api.openapi import file_responses
from studyapp.exports import csv_text
from studyapp.models import DbId
from studyapp.models.robot import (
    Ack,
    BagImportPublic,
    ConnectionCheck,
    EstopReset,
    OutcomeCorrection,
    RobotSettingsPublic,
    RobotSettingsUpdate,
    RunInterrupt,
    RunPublic,
    TrialMetrics,
)
from studyapp.services import robot as svc
from studyapp.services import robot_link, telemetry
from studyapp.services.agent_client import LinkConfig, check_connection
from studyapp.services.telemetry import SeqGap

router = APIRouter(prefix="/api", tags=["robot"])


def link_of(app: FastAPI) -> tuple[LinkConfig, robot_link.Heartbeats]:
    """The app's link timing and heartbeat tasks (made on first use, at the latest at
    start-up; a test may set ``app.state.robot_link_config`` before)."""
    state = app.state
    if not hasattr(state, "robot_heartbeats"):
        config = getattr(state, "robot_link_config", None) or LinkConfig()
        state.robot_link_config = config
        state.robot_heartbeats = robot_link.Heartbeats(state.database, config)
    return state.robot_link_config, state.robot_heartbeats


def telemetry_url(request: Request) -> str:
    return public_url(request, "/api/robot/telemetry")


def _bearer(request: Request) -> str | None:
    h = request.headers.get("authorization", "")
    return h[7:].strip() if h[:7].lower() == "bearer " else None


# --------------------------------------------------------------------------- telemetry
@router.post("/robot/telemetry", responses={
    200: {"model": Ack, "description": "the batch is stored (or was already)"},
    409: {"description": "sequence gap: send the batch expected_seq first",
          "content": {"application/json": {"schema": {
              "type": "object", "required": ["detail", "expected_seq"],
              "properties": {"detail": {"type": "string"},
                             "expected_seq": {"type": "integer"}}}}}}})
async def post_telemetry(request: Request, database: DatabaseDep) -> Response:
    """A telemetry batch from the agent (bearer = the study's robot token). The token is
    checked before the body is read: a wrong one is 401 without reading or parsing it (a
    bad body with a right token: 422)."""
    token = _bearer(request)

    def check() -> None:
        with database.read() as s:
            telemetry.check_token(session=s, token=token)

    await anyio.to_thread.run_sync(check)
    try:
        batch = telemetry.parse_batch(await request.body())
    except ValidationError as exc:
        # without the input: it may be a whole sample, or a number JSON cannot carry back (inf)
        raise RequestValidationError(
            [{**e, "loc": ("body", *e["loc"])}
             for e in exc.errors(include_url=False, include_input=False)]
        ) from exc
    try:
        async with database.loop_write_queue(), database.write_async() as s:
            result = telemetry.ingest_batch(session=s, token=token, batch=batch)
            svc.settle_from_batch(session=s, result=result)
    except SeqGap as exc:
        return JSONResponse({"detail": exc.message, "expected_seq": exc.expected_seq},
                            status_code=409)
    return Response(Ack(acked_seq=result.acked_seq).model_dump_json(),
                    media_type="application/json")


# --------------------------------------------------------------------------- settings
@router.get("/studies/{study_id}/robot")
def get_robot(study_id: DbId, session: SessionDep, _user: Reader) -> RobotSettingsPublic:
    return svc.settings_public(svc.read_settings(session=session, study_id=study_id))


@router.put("/studies/{study_id}/robot")
def put_robot(study_id: DbId, body: RobotSettingsUpdate, session: SessionDep,
              user: Writer) -> RobotSettingsPublic:
    return svc.settings_public(svc.set_settings(session=session, study_id=study_id, data=body,
                                                actor=actor_of(user)))


@router.post("/studies/{study_id}/robot/check")
def check_robot(request: Request, study_id: DbId, database: DatabaseDep,
                _user: Writer) -> ConnectionCheck:
    with database.read() as s:
        row = svc.require_settings(session=s, study_id=study_id)
    return check_connection(row=row, config=link_of(request.app)[0])


@router.post("/studies/{study_id}/robot/estop-reset")
async def reset_estop(request: Request, study_id: DbId, database: DatabaseDep, user: Writer,
                      body: EstopReset | None = None) -> dict[str, object]:
    """Unlatch the agent's e-stop (``POST /estop/reset`` there; audited)."""
    config = link_of(request.app)[0]
    return await anyio.to_thread.run_sync(lambda: robot_link.estop_reset(
        database=database, study_id=study_id, actor=actor_of(user), config=config,
        reason=body.reason if body else ""))


# --------------------------------------------------------------------------- runs
@router.post("/trials/{trial_id}/runs", status_code=201)
async def start_run(request: Request, trial_id: DbId, database: DatabaseDep,
                    user: Writer) -> RunPublic:
    """Send the trial to the agent (a new attempt); the heartbeat starts with it."""
    config, beats = link_of(request.app)

    url = telemetry_url(request)
    run = svc.run_public(await anyio.to_thread.run_sync(lambda: svc.start_trial_run(
        database=database, trial_id=trial_id, telemetry_url=url, actor=actor_of(user),
        config=config)))
    beats.ensure(run.id)
    return run


@router.get("/trials/{trial_id}/runs")
def list_runs(trial_id: DbId, session: SessionDep, _user: Reader) -> list[RunPublic]:
    return [svc.run_public(r) for r in svc.trial_runs(session=session, trial_id=trial_id)]


@router.get("/runs/{run_pk}")
def get_run(run_pk: DbId, session: SessionDep, _user: Reader) -> RunPublic:
    return svc.run_public(svc.get_run(session=session, run_pk=run_pk))


@router.post("/runs/{run_pk}/interrupt")
async def interrupt_run(request: Request, run_pk: DbId, body: RunInterrupt,
                        database: DatabaseDep, user: Writer) -> RunPublic:
    """Mark a live run ``interrupted`` by hand (reason audited; its trial can run again);
    the agent is then asked to stop it."""
    config = link_of(request.app)[0]
    return svc.run_public(await anyio.to_thread.run_sync(lambda: robot_link.interrupt_run(
        database=database, run_pk=run_pk, reason=body.reason, actor=actor_of(user),
        config=config)))


RunAction = Literal["stop", "estop", "resume"]


class _RunActionPath(Convertor[str]):
    """``{action:run_action}``: the route matches only its actions, so ``POST`` on a sibling
    path (``/api/runs/1/bag``, a GET route) is a 405 with ``Allow``, not this route's 422."""

    regex = "|".join(get_args(RunAction))

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("run_action", _RunActionPath())


@router.post("/runs/{run_pk}/{action:run_action}")
async def run_action(request: Request, run_pk: DbId, action: RunAction,
                     database: DatabaseDep, _user: Writer) -> dict[str, object]:
    """Stop, e-stop or resume the run at the agent (its events then settle the outcome); a
    live run the agent no longer knows (404: it restarted) is settled ``interrupted``."""
    config, beats = link_of(request.app)
    answer = await anyio.to_thread.run_sync(lambda: robot_link.run_action(
        database=database, run_pk=run_pk, action=action, config=config))
    if action == "resume":
        beats.ensure(run_pk)
    return answer


@router.get("/runs/{run_pk}/metrics")
def run_metrics(run_pk: DbId, session: SessionDep, _user: Reader) -> TrialMetrics:
    return svc.run_metrics(session=session, run_pk=run_pk)


@router.post("/trials/{trial_id}/outcome")
def correct_outcome(trial_id: DbId, body: OutcomeCorrection, session: SessionDep,
                    user: Writer) -> dict[str, object]:
    t = svc.correct_outcome(session=session, trial_id=trial_id, outcome=body.outcome,
                            reason=body.reason, actor=actor_of(user))
    return {"trial_id": t.id, "status": t.status.value,
            "outcome": t.outcome.value if t.outcome else None}


# --------------------------------------------------------------------------- logs
@router.get("/trials/{trial_id}/log.csv", response_class=Response,
            responses=file_responses("text/csv"))
def trial_log_csv(trial_id: DbId, session: SessionDep, _user: Reader) -> Response:
    samples, _events = telemetry.log_frames(session=session, trial_ids=[trial_id])
    return Response(csv_text(samples), media_type="text/csv",
                    headers={"Content-Disposition":
                             f'attachment; filename="trial{trial_id}-log.csv"'})


@router.get("/runs/{run_pk}/bag")
def run_bag(run_pk: DbId, session: SessionDep, _user: Reader,
            storage: Annotated[bags.Storage, Query()] = "mcap",
            distro: Annotated[bags.Distro, Query()] = bags.DEFAULT_DISTRO) -> Response:
    """The run as a zipped ROS 2 bag folder (``metadata.yaml`` + the storage file), message
    definitions of ROS 2 ``distro``."""
    data = bags.export_run_zip(session=session, run_pk=run_pk, storage=storage, distro=distro)
    return Response(data, media_type="application/zip", headers={
        "Content-Disposition": f'attachment; filename="run{run_pk}-{storage}.zip"'})


@router.post("/trials/{trial_id}/bag", status_code=201)
async def import_bag(trial_id: DbId, upload: UploadFile, database: DatabaseDep,
                     settings: SettingsDep, user: Writer) -> BagImportPublic:
    """Attach a ROS 2 bag recorded on a robot (a zip of the bag folder, a bare ``.mcap`` or
    ``.db3``): its trajectory is stored as a run of the trial; ``warnings`` says what it
    lacks (e.g. no ``/scan``). 422 naming the topic for a bad bag, 413 for a zip that
    unpacks past the limits; nothing stored on either."""
    data = await upload.read()
    name = upload.filename or "upload"
    limits = bags.UnpackLimits(max_unpacked_bytes=settings.bag_max_unpacked_bytes,
                               max_members=settings.bag_max_members)

    def work() -> BagImportPublic:
        done = bags.import_upload(database=database, trial_id=trial_id, filename=name,
                                  data=data, actor=actor_of(user), limits=limits)
        return BagImportPublic(**svc.run_public(done.run).model_dump(), warnings=done.warnings)

    return await anyio.to_thread.run_sync(work)
