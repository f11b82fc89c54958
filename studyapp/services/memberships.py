"""Per-study membership: who sees and changes which study.

A study (every version: membership is keyed by the study ``key``) is visible to admins and to
its members only; to anyone else it does not exist (404). A member's :class:`StudyRole`
decides what they may do there: ``owner`` everything including the members, ``experimenter``
everything but the members, ``observer`` reads. The account's global role still caps it (a
global ``observer`` never writes). The creator of a study becomes its owner.

:func:`study_key_of` finds the study behind any id a route names (study, participant, session,
block, trial, robot run; :func:`studyapp.services.scope.study_id_of`), so one check
(:func:`check_access`) guards every study-scoped route.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlmodel import Session, col, select

from studyapp.errors import Conflict, Forbidden, NotFound
from studyapp.models import (
    Experimenter,
    Role,
    Study,
    StudyMember,
    StudyMemberCreate,
    StudyMemberPublic,
    StudyRole,
    utcnow,
)
from studyapp.services import audit
from studyapp.services.common import get_or_404
from studyapp.services.scope import ID_PARAMS, study_id_of

__all__ = ["ID_PARAMS", "NO_STUDY", "StudyPermissions", "add_owner", "check_access",
           "list_members", "permissions", "remove_member", "role_in", "set_member",
           "study_id_of", "study_key_of", "visible_keys"]


def study_key_of(session: Session, param: str, ident: int) -> str | None:
    sid = study_id_of(session, param, ident)
    study = session.get(Study, sid) if sid else None
    return study.key if study else None


def role_in(session: Session, user: Experimenter, study_key: str) -> StudyRole | None:
    """The user's role in the study (admins: ``owner``), ``None`` for non-members."""
    if user.role is Role.admin:
        return StudyRole.owner
    row = session.exec(select(StudyMember).where(
        StudyMember.study_key == study_key, StudyMember.experimenter_id == user.id)).first()
    return row.role if row else None


@dataclass(frozen=True)
class StudyPermissions:
    """What a user may do on one study: the one decision behind the server's 403s
    (:func:`check_access`) and the console's forms (shown only where allowed).

    ``role``: the user's role there (``None``: no study in view); ``write``: change the
    study's data (protocol, participants, sessions, trials, ratings' sessions, robot);
    ``manage``: its members; ``reopen``: reopen an ended session (admins)."""

    role: StudyRole | None = None
    write: bool = False
    manage: bool = False
    reopen: bool = False


#: a page without a study in view: no study forms
NO_STUDY = StudyPermissions()


def permissions(*, session: Session, user: Experimenter, study_key: str) -> StudyPermissions:
    """The user's permissions on the study; :class:`NotFound` (404) for a non-member.

    A study role ``observer`` or a global ``observer`` account never writes; owners (admins
    count as owners everywhere) manage members; only admins reopen sessions."""
    role = role_in(session, user, study_key)
    if role is None:
        raise NotFound("study not found (or you are not a member)")
    write = role is not StudyRole.observer and user.role is not Role.observer
    return StudyPermissions(role=role, write=write, manage=write and role is StudyRole.owner,
                            reopen=user.role is Role.admin)


def check_access(*, session: Session, user: Experimenter, study_key: str,
                 write: bool = False, manage: bool = False) -> StudyPermissions:
    """:func:`permissions`, refused with :class:`Forbidden` (403) when ``write`` needs more
    than observer or ``manage`` needs owner."""
    can = permissions(session=session, user=user, study_key=study_key)
    if manage and not can.manage:
        raise Forbidden("only the study's owners and admins manage its members")
    if write and not can.write:
        raise Forbidden("observers cannot change the study")
    return can


def visible_keys(*, session: Session, user: Experimenter) -> set[str] | None:
    """The study keys the user may see (``None``: all, for admins)."""
    if user.role is Role.admin:
        return None
    return set(session.exec(select(StudyMember.study_key).where(
        StudyMember.experimenter_id == user.id)))


def add_owner(*, session: Session, study_key: str, experimenter_id: int) -> None:
    """Make the creator the owner of a new study (no commit: joins the creation)."""
    session.add(StudyMember(study_key=study_key, experimenter_id=experimenter_id,
                            role=StudyRole.owner, added_at=utcnow()))


def _public(row: StudyMember, username: str) -> StudyMemberPublic:
    return StudyMemberPublic(study_key=row.study_key, experimenter_id=row.experimenter_id,
                             username=username, role=row.role)


def list_members(*, session: Session, study_id: int) -> list[StudyMemberPublic]:
    study = get_or_404(session, Study, study_id, "study")
    rows = session.exec(select(StudyMember, Experimenter.username).join(
        Experimenter, col(Experimenter.id) == col(StudyMember.experimenter_id)).where(
        StudyMember.study_key == study.key).order_by(col(StudyMember.id))).all()
    return [_public(row, name) for row, name in rows]


def set_member(*, session: Session, study_id: int, data: StudyMemberCreate,
               actor: str) -> StudyMemberPublic:
    """Add a member or change their role (audited); the last owner keeps the owner role."""
    study = get_or_404(session, Study, study_id, "study")
    user = get_or_404(session, Experimenter, data.experimenter_id, "experimenter")
    row = session.exec(select(StudyMember).where(
        StudyMember.study_key == study.key, StudyMember.experimenter_id == user.id)).first()
    old = row.role if row else None
    if old is StudyRole.owner and data.role is not StudyRole.owner:
        _keep_an_owner(session, study.key)
    if row is None:
        row = StudyMember(study_key=study.key, experimenter_id=user.id or 0, role=data.role,
                          added_at=utcnow())
    row.role = data.role
    session.add(row)
    audit.append(session=session, actor=actor, entity="study", entity_id=study.id,
                 field=f"member:{user.username}", old=old, new=data.role)
    session.commit()
    return _public(row, user.username)


def remove_member(*, session: Session, study_id: int, experimenter_id: int, actor: str) -> None:
    """Remove a member (audited); 409 for the study's last owner."""
    study = get_or_404(session, Study, study_id, "study")
    row = session.exec(select(StudyMember).where(
        StudyMember.study_key == study.key, StudyMember.experimenter_id == experimenter_id)
    ).first()
    if row is None:
        raise NotFound(f"experimenter {experimenter_id} is not a member of study {study_id}")
    if row.role is StudyRole.owner:
        _keep_an_owner(session, study.key)
    user = session.get(Experimenter, experimenter_id)
    audit.append(session=session, actor=actor, entity="study", entity_id=study.id,
                 field=f"member:{user.username if user else experimenter_id}", old=row.role)
    session.delete(row)
    session.commit()


def _keep_an_owner(session: Session, study_key: str) -> None:
    owners = session.exec(select(StudyMember).where(
        StudyMember.study_key == study_key, StudyMember.role == StudyRole.owner)).all()
    if len(owners) <= 1:
        raise Conflict("a study keeps at least one owner: make another member owner first")
