"""Login / logout for the JSON API (the same cookie session as the HTML console)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from studyapp.api.deps import (
    Admin,
    CurrentExperimenter,
    DatabaseDep,
    SessionDep,
    SettingsDep,
    SignedIn,
    actor_of,
    client_ip,
    end_login,
)
from studyapp.core.security import csrf_token, login_session
from studyapp.models import DbId, ExperimenterPublic, LoginSessionPublic
from studyapp.services import accounts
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
          settings: SettingsDep, me: SignedIn) -> LoginResponse:
    user = svc.authenticate(session=session, settings=settings, username=body.username,
                            password=body.password, client_ip=client_ip(request),
                            signed_in=me.username if me else None)
    key = accounts.open_login(session=session, experimenter_id=user.id or 0,
                              client_ip=client_ip(request),
                              user_agent=request.headers.get("user-agent", ""))
    login_session(request, key)
    return LoginResponse(experimenter=ExperimenterPublic.model_validate(user),
                         csrf_token=csrf_token(request))


@router.post("/logout", status_code=204)
def logout(request: Request, database: DatabaseDep) -> None:
    """End the login session on the server (the cookie no longer logs anyone in)."""
    end_login(request, database)


@router.get("/sessions")
def list_sessions(session: SessionDep, _user: Admin, settings: SettingsDep,
                  include_ended: bool = False) -> list[LoginSessionPublic]:
    """Login sessions (admins): open ones, or all with ``include_ended``."""
    return accounts.list_logins(session=session, active_only=not include_ended,
                                max_age_s=settings.session_max_age_s)


@router.post("/sessions/{login_id}/revoke", status_code=204)
def revoke_session(login_id: DbId, session: SessionDep,
                   user: Admin) -> None:
    """End someone's login session (admins; audited)."""
    accounts.revoke_login(session=session, login_id=login_id, actor=actor_of(user))


@router.get("/me")
def me(user: CurrentExperimenter, request: Request) -> LoginResponse:
    return LoginResponse(experimenter=ExperimenterPublic.model_validate(user),
                         csrf_token=csrf_token(request))
