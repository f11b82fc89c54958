"""Experimenter accounts and login with throttling.

Throttling: each failed login for (username, client address) is stored; when the most recent
``settings.login_max_failures`` failures fall within ``settings.login_window_s``, that pair is
locked until ``settings.login_lockout_s`` after the last of them (:class:`LoginLocked`, 429),
even for the right password. The account alone is throttled the same way with
``settings.login_account_max_failures`` failures from any address (so rotating addresses does
not help a guesser). A successful login clears the pair's failures.

The account-wide lock must not let a stranger lock the account's owners out (a phone on the
study network failing 20 times from 20 addresses): it does not refuse

- a device already signed in as the account (its login session is valid; ``signed_in``),
  which passes every lock (its wrong passwords still count);
- the right password from a *known address*, one the account signed in from before
  (:func:`studyapp.services.accounts.known_address`); that address's own pair lock still
  applies, and a wrong password from it is a 401 that counts.

Admins end a lock early with :func:`unlock_login` (the console's accounts page and
``POST /api/experimenters/{id}/unlock``; audited); :func:`login_lock` says how it stands.

The last active admin can be neither demoted nor deactivated (409); deactivating an account
revokes its login sessions.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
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


@dataclass(frozen=True)
class LoginLock:
    """How an account's throttling stands: ``failures`` stored (within the window and the
    lockout), ``locked_s`` seconds left of its account-wide lock (0: none)."""

    failures: int
    locked_s: float


def login_lock(*, session: Session, settings: Settings, username: str,
               now: dt.datetime | None = None) -> LoginLock:
    """The account's stored failures and account-wide lock (the accounts page shows it)."""
    now = now or utcnow()
    failures = session.exec(select(func.count()).select_from(LoginAttempt).where(
        LoginAttempt.username == username)).one()
    return LoginLock(failures=int(failures), locked_s=_remaining(
        session, settings, now, settings.login_account_max_failures,
        LoginAttempt.username == username))


def unlock_login(*, session: Session, experimenter_id: int, actor: str) -> int:
    """End the account's throttling now: its stored failures from every address are deleted
    (audited: ``login_failures`` old -> 0); returns how many there were."""
    user = get_or_404(session, Experimenter, experimenter_id, "experimenter")
    rows = col(LoginAttempt.username) == user.username
    n = int(session.exec(select(func.count()).select_from(LoginAttempt).where(rows)).one())
    session.exec(delete(LoginAttempt).where(rows))
    audit.append(session=session, actor=actor, entity="experimenter", entity_id=user.id,
                 field="login_failures", old=n, new=0)
    session.commit()
    return n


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


def _refusal(session: Session, settings: Settings, *, user: Experimenter | None,
             username: str, client_ip: str, signed_in: str | None,
             now: dt.datetime) -> float:
    """Seconds left of the lock that refuses this try (0: it may try), by the rules above."""
    if user is not None and signed_in == username:
        return 0.0
    pair = _remaining(session, settings, now, settings.login_max_failures,
                      LoginAttempt.username == username, LoginAttempt.client_ip == client_ip)
    if pair > 0:
        return pair
    account = _remaining(session, settings, now, settings.login_account_max_failures,
                         LoginAttempt.username == username)
    if account > 0 and user is not None and accounts.known_address(
            session=session, experimenter_id=user.id or 0, client_ip=client_ip):
        return 0.0
    return account


def authenticate(
    *,
    session: Session,
    settings: Settings,
    username: str,
    password: str,
    client_ip: str,
    signed_in: str | None = None,
    now: dt.datetime | None = None,
) -> Experimenter:
    """The active account for ``username``/``password``.

    ``signed_in``: the username of the requesting device's own valid login session, if any.
    Raises :class:`LoginLocked` (429) while throttled (see the module doc for who passes an
    account-wide lock), :class:`Unauthorized` (401) otherwise on a wrong username, password
    or an inactive account (the failure is recorded).
    """
    now = now or utcnow()
    username = username.strip()[:64]
    client_ip = (client_ip or "unknown")[:64]
    user = session.exec(select(Experimenter).where(Experimenter.username == username)).first()
    remaining = _refusal(session, settings, user=user, username=username, client_ip=client_ip,
                         signed_in=signed_in, now=now)
    if remaining > 0:
        raise LoginLocked(
            f"too many failed logins; try again in {int(remaining) + 1} s",
            retry_after_s=remaining,
        )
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
