"""Experimenter accounts and login with throttling.

Throttling: each failed login for (username, client address) is stored; when the most recent
``settings.login_max_failures`` failures fall within ``settings.login_window_s``, that pair is
locked until ``settings.login_lockout_s`` after the last of them (:class:`LoginLocked`, 429),
even for the right password. The account alone is throttled the same way with
``settings.login_account_max_failures`` failures from any address (so rotating addresses does
not help a guesser). A successful login clears the pair's failures.

The last active admin can be neither demoted nor deactivated (409); deactivating an account
revokes its login sessions.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import delete, func
from sqlalchemy.exc import IntegrityError
from sqlmodel import Session, col, select

from studyapp.core.config import Settings
from studyapp.core.security import hash_password, verify_password
from studyapp.errors import Conflict, LoginLocked, Unauthorized
from studyapp.models import (
    Experimenter,
    ExperimenterCreate,
    ExperimenterUpdate,
    LoginAttempt,
    Role,
    utcnow,
)
from studyapp.services import accounts, audit
from studyapp.services.common import get_or_404, set_audited


def create_experimenter(*, session: Session, data: ExperimenterCreate, actor: str) -> Experimenter:
    """A new account; 409 if the username is taken."""
    if session.exec(select(Experimenter).where(Experimenter.username == data.username)).first():
        raise Conflict(f"username {data.username!r} is taken")
    user = Experimenter(
        username=data.username,
        role=data.role,
        password_hash=hash_password(data.password),
        created_at=utcnow(),
    )
    session.add(user)
    try:
        session.flush()
    except IntegrityError as exc:
        session.rollback()
        raise Conflict(f"username {data.username!r} is taken") from exc
    audit.append(session=session, actor=actor, entity="experimenter", entity_id=user.id, field="*",
                 new={"username": user.username, "role": user.role.value})
    session.commit()
    return user


def get_experimenter(*, session: Session, experimenter_id: int) -> Experimenter:
    return get_or_404(session, Experimenter, experimenter_id, "experimenter")


def list_experimenters(*, session: Session) -> list[Experimenter]:
    return list(session.exec(select(Experimenter).order_by(col(Experimenter.id))))


def _is_last_admin(session: Session, user: Experimenter) -> bool:
    if user.role is not Role.admin or not user.active:
        return False
    admins = session.exec(select(func.count()).select_from(Experimenter).where(
        Experimenter.role == Role.admin, col(Experimenter.active).is_(True))).one()
    return int(admins) <= 1


def update_experimenter(
    *, session: Session, experimenter_id: int, data: ExperimenterUpdate, actor: str
) -> Experimenter:
    """Change role, active flag or password (audited); 409 for the last active admin's
    demotion or deactivation."""
    user = get_experimenter(session=session, experimenter_id=experimenter_id)
    demotes = data.role is not None and data.role is not Role.admin
    if (demotes or data.active is False) and _is_last_admin(session, user):
        raise Conflict(f"{user.username} is the last active admin: make another admin first")
    if data.active is False:
        accounts.revoke_all(session=session, experimenter_id=user.id or 0)
    for name in ("role", "active"):
        value = getattr(data, name)
        if value is not None:
            set_audited(session, user, entity="experimenter", field=name, value=value, actor=actor)
    if data.password is not None:
        audit.append(session=session, actor=actor, entity="experimenter", entity_id=user.id,
                     field="password_hash", old="***", new="***")
        user.password_hash = hash_password(data.password)
    session.add(user)
    session.commit()
    return user


def _lock_remaining_s(
    *, session: Session, settings: Settings, username: str, client_ip: str, now: dt.datetime
) -> float:
    """Seconds left of the longer lock: the (account, address) pair's or the account's."""
    pair = _remaining(session, settings, now, settings.login_max_failures,
                      LoginAttempt.username == username, LoginAttempt.client_ip == client_ip)
    account = _remaining(session, settings, now, settings.login_account_max_failures,
                         LoginAttempt.username == username)
    return max(pair, account)


def _remaining(session: Session, settings: Settings, now: dt.datetime, n: int,
               *where: Any) -> float:
    recent = list(session.exec(
        select(LoginAttempt.at).where(*where).order_by(col(LoginAttempt.at).desc()).limit(n)))
    if len(recent) < n:
        return 0.0
    last, first = recent[0], recent[-1]
    if (last - first).total_seconds() > settings.login_window_s:
        return 0.0
    return max(0.0, settings.login_lockout_s - (now - last).total_seconds())


def authenticate(
    *,
    session: Session,
    settings: Settings,
    username: str,
    password: str,
    client_ip: str,
    now: dt.datetime | None = None,
) -> Experimenter:
    """The active account for ``username``/``password``.

    Raises :class:`LoginLocked` (429) while throttled, :class:`Unauthorized` (401) otherwise
    on a wrong username, password or an inactive account (the failure is recorded).
    """
    now = now or utcnow()
    username = username.strip()[:64]
    client_ip = (client_ip or "unknown")[:64]
    remaining = _lock_remaining_s(
        session=session, settings=settings, username=username, client_ip=client_ip, now=now
    )
    if remaining > 0:
        raise LoginLocked(
            f"too many failed logins; try again in {int(remaining) + 1} s",
            retry_after_s=remaining,
        )
    user = session.exec(select(Experimenter).where(Experimenter.username == username)).first()
    ok = verify_password(user.password_hash if user else None, password)
    if not ok or user is None or not user.active:
        horizon = now - dt.timedelta(seconds=max(settings.login_window_s,
                                                 settings.login_lockout_s))
        session.exec(delete(LoginAttempt).where(col(LoginAttempt.at) < horizon))
        session.add(LoginAttempt(username=username, client_ip=client_ip, at=now))
        session.commit()
        raise Unauthorized("wrong username or password")
    session.exec(
        delete(LoginAttempt).where(
            col(LoginAttempt.username) == username, col(LoginAttempt.client_ip) == client_ip
        )
    )
    session.commit()
    return user
