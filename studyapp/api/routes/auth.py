"""Login / logout for the JSON API (the same cookie session as the HTML console)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from studyapp.api.deps import CurrentExperimenter, SessionDep, SettingsDep, client_ip
from studyapp.core.security import csrf_token, login_session, logout_session
from studyapp.models import ExperimenterPublic
from studyapp.services import experimenters as svc

router = APIRouter(prefix="/api/auth", tags=["auth"])


class LoginRequest(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=256)


class LoginResponse(BaseModel):
    experimenter: ExperimenterPublic
    csrf_token: str


@router.post("/login")
def login(body: LoginRequest, request: Request, session: SessionDep,
          settings: SettingsDep) -> LoginResponse:
    user = svc.authenticate(session=session, settings=settings, username=body.username,
                            password=body.password, client_ip=client_ip(request))
    login_session(request, user.id or 0)
    return LoginResponse(experimenter=ExperimenterPublic.model_validate(user),
                         csrf_token=csrf_token(request))


@router.post("/logout", status_code=204)
def logout(request: Request) -> None:
    logout_session(request)


@router.get("/me")
def me(user: CurrentExperimenter, request: Request) -> LoginResponse:
    return LoginResponse(experimenter=ExperimenterPublic.model_validate(user),
                         csrf_token=csrf_token(request))
