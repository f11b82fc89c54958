"""Server-side login sessions: open at login, resolve per request, end at logout or revoke.

The cookie carries a random key (:func:`studyapp.core.security.new_login_key`); the
:class:`~studyapp.models.LoginSession` row stores only ``sha256(key)``. A session is valid
while its row exists, is not revoked, is younger than ``settings.session_max_age_s`` and its
account is active. Revoking (an admin, or deactivating the account) is audited.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import func, update
from sqlmodel import Session, col, select

from studyapp.core.security import hash_token, new_login_key
from studyapp.models import Experimenter, LoginSession, LoginSessionPublic, utcnow
from studyapp.services import audit
from studyapp.services.common import get_or_404


def open_login(*, session: Session, experimenter_id: int, client_ip: str,
               user_agent: str) -> str:
    """A new login session for the account; returns the key for the cookie (commits)."""
    key = new_login_key()
    session.add(LoginSession(key_hash=hash_token(key), experimenter_id=experimenter_id,
                             created_at=utcnow(), client_ip=client_ip[:64],
                             user_agent=user_agent[:200]))
    session.commit()
    return key


def resolve_login(*, session: Session, key: str, max_age_s: float,
                  now: dt.datetime | None = None) -> Experimenter | None:
    """The active account of a valid, unrevoked login session ``key``, else ``None``."""
    now = now or utcnow()
    row = session.exec(select(LoginSession).where(LoginSession.key_hash == hash_token(key))
                       ).first()
    if row is None or row.revoked_at is not None:
        return None
    if (now - row.created_at).total_seconds() > max_age_s:
        return None
    user = session.get(Experimenter, row.experimenter_id)
    return user if user is not None and user.active else None


def known_address(*, session: Session, experimenter_id: int, client_ip: str) -> bool:
    """Whether the account ever signed in from ``client_ip`` (a login session row from it,
    ended or not): the login throttle's "known address"."""
    if not client_ip or client_ip == "unknown":
        return False
    return session.exec(select(LoginSession.id).where(
        LoginSession.experimenter_id == experimenter_id,
        LoginSession.client_ip == client_ip[:64]).limit(1)).first() is not None


def close_login(*, session: Session, key: str) -> None:
    """End the login session ``key`` (logout); nothing happens for an unknown key."""
    session.exec(update(LoginSession).where(col(LoginSession.key_hash) == hash_token(key),
                                            col(LoginSession.revoked_at).is_(None))
                 .values(revoked_at=utcnow()))
    session.commit()


def list_logins(*, session: Session, active_only: bool = True,
                max_age_s: float | None = None) -> list[LoginSessionPublic]:
    """Login sessions, newest first, with the account name; ``active_only`` drops revoked
    ones and (given ``max_age_s``) expired ones."""
    q = select(LoginSession, Experimenter.username).join(
        Experimenter, col(Experimenter.id) == col(LoginSession.experimenter_id))
    if active_only:
        q = q.where(col(LoginSession.revoked_at).is_(None))
        if max_age_s is not None:
            q = q.where(col(LoginSession.created_at) >= utcnow() - dt.timedelta(
                seconds=max_age_s))
    rows = session.exec(q.order_by(col(LoginSession.id).desc())).all()
    return [LoginSessionPublic(username=name, **row.model_dump(exclude={"key_hash"}))
            for row, name in rows]


def revoke_login(*, session: Session, login_id: int, actor: str) -> LoginSession:
    """Revoke one login session (audited; revoking twice changes nothing)."""
    row = get_or_404(session, LoginSession, login_id, "login session")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        audit.append(session=session, actor=actor, entity="login_session", entity_id=row.id,
                     field="revoked_at", new=row.revoked_at.isoformat())
        session.add(row)
    session.commit()
    return row


def revoke_all(*, session: Session, experimenter_id: int) -> int:
    """Revoke every open login session of an account (no commit); how many."""
    result = session.exec(update(LoginSession).where(
        col(LoginSession.experimenter_id) == experimenter_id,
        col(LoginSession.revoked_at).is_(None)).values(revoked_at=utcnow()))
    return int(result.rowcount or 0)


def last_logins(*, session: Session) -> dict[int, dt.datetime]:
    """Account id -> when it last logged in (its newest login session); absent: never."""
    rows = session.exec(select(LoginSession.experimenter_id, func.max(LoginSession.created_at))
                        .group_by(col(LoginSession.experimenter_id))).all()
    return {int(eid): at for eid, at in rows if at is not None}
