"""Ratings: submission by participant token, idempotent by ``client_submission_id``.

Checks, in order: the token names a participant who has not withdrawn (else 404); the block
exists (else 422 on ``block_id``); the block belongs to a session the participant is in
(else 404: a token never reveals other participants' blocks); the block's trials have all
ended (completed or aborted) and its session is not over (completed, aborted, no-show), else
409 (:data:`RATE_AFTER_RUNS`, :data:`SESSION_OVER`); ``item`` is one of the study
version's rating items (422 on ``item``); ``value`` is an int 1..7 (422 on ``value``; 0, 8,
3.5, "x", true are all refused). A ``client_submission_id`` seen before returns the stored row
(``created=False``) when it is the same rating, 409 when it is not; a second rating of the
same (participant, block, item) under a new id is 409. Each stored rating is audited.
"""

from __future__ import annotations

import hmac
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import Table, and_, bindparam, func, insert, or_
from sqlalchemy import inspect as sa_inspect
from sqlalchemy import select as core_select
from sqlalchemy.exc import IntegrityError
from sqlmodel import Session, col, select

from studyapp.core.security import hash_token
from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import (
    SCALE_MAX,
    SCALE_MIN,
    Block,
    GroupMember,
    Participant,
    Rating,
    RatingCreate,
    RatingPublic,
    Study,
    StudySession,
    Trial,
    TrialStatus,
    local_utc_offset_min,
    utcnow,
)
from studyapp.services import audit

#: the 409 for a block whose trials have not all ended (the form shows it as it is)
RATE_AFTER_RUNS = "rate after the robot's runs: the trials of this block have not all ended"
#: the 409 for a block of a session that is over
SESSION_OVER = "this session is over: its ratings are closed"
#: trial statuses after which its block may be rated, and session statuses that close ratings
_ENDED = (TrialStatus.completed.name, TrialStatus.aborted.name)
_OVER = ("completed", "aborted", "no_show")


def parse_value(raw: object, *, field: str = "value") -> int:
    """An int in 1..7 from an int or a digit string (form posts); :class:`Invalid` otherwise."""
    if isinstance(raw, bool):
        raise Invalid("must be an integer 1-7", field=field)
    if isinstance(raw, str) and raw.strip().isdigit():
        raw = int(raw.strip())
    if not isinstance(raw, int):
        raise Invalid("must be an integer 1-7", field=field)
    if not SCALE_MIN <= raw <= SCALE_MAX:
        raise Invalid(f"must be between {SCALE_MIN} and {SCALE_MAX}", field=field)
    return raw


@dataclass(frozen=True)
class RatingContext:
    """What a submission is checked against (read with plain column queries: hot path)."""

    participant_id: int
    participant_code: str
    block_id: int
    item_keys: tuple[str, ...]
    study_id: int  # the participant's study (the audit rows' attribution)


# The hot path's statements, built once on the tables (Core, not ORM entities) and run on the
# session's connection: the ORM layer (entity loading, bulk-insert persistence) cost more than
# SQLite itself here. Values are bound per call.
_P: Table = cast(Table, sa_inspect(Participant).local_table)
_B: Table = cast(Table, sa_inspect(Block).local_table)
_G: Table = cast(Table, sa_inspect(GroupMember).local_table)
_S: Table = cast(Table, sa_inspect(StudySession).local_table)
_ST: Table = cast(Table, sa_inspect(Study).local_table)
_R: Table = cast(Table, sa_inspect(Rating).local_table)
_T: Table = cast(Table, sa_inspect(Trial).local_table)

_BY_TOKEN = core_select(_P.c.id, _P.c.code, _P.c.token_hash, _P.c.withdrawn_at,
                        _P.c.study_id).where(
    _P.c.token_hash == bindparam("digest"))
# token and block in one statement: the participant's row plus the block's study protocol
# (NULL: no such block) and whether the participant is in the block's session
_BLOCK_SESSION = core_select(_B.c.session_id).where(_B.c.id == bindparam("block_id"))
_BY_TOKEN_AND_BLOCK = core_select(
    *_BY_TOKEN.selected_columns,
    core_select(_ST.c.protocol)
    .select_from(_B.join(_S, _S.c.id == _B.c.session_id).join(_ST, _ST.c.id == _S.c.study_id))
    .where(_B.c.id == bindparam("block_id")).scalar_subquery().label("protocol"),
    core_select(_G.c.group_id).where(_G.c.session_id == _BLOCK_SESSION.scalar_subquery(),
                                _G.c.participant_id == _P.c.id).exists().label("in_session"),
    core_select(_S.c.status).where(_S.c.id == _BLOCK_SESSION.scalar_subquery())
    .scalar_subquery().label("session_status"),
    core_select(_T.c.id).where(_T.c.block_id == bindparam("block_id"),
                               _T.c.status.not_in(_ENDED)).exists().label("open_trials"),
).where(_P.c.token_hash == bindparam("digest"))
# the row with this client_submission_id and/or the row of this (participant, block, item):
# both checks in one statement (each side is a unique index)
_RATING_COLS = (_R.c.id, _R.c.participant_id, _R.c.block_id, _R.c.item, _R.c.value,
                _R.c.client_submission_id, _R.c.submitted_at)
_CID_OR_SAME_ITEM = core_select(*_RATING_COLS).where(or_(
    _R.c.client_submission_id == bindparam("cid"),
    and_(_R.c.participant_id == bindparam("pid"), _R.c.block_id == bindparam("block_id"),
         _R.c.item == bindparam("item"))))
_BY_CID = core_select(*_RATING_COLS).where(_R.c.client_submission_id == bindparam("cid"))
_INSERT = insert(_R).returning(_R.c.id)


def rating_context(*, session: Session, token: str, block_id: object,
                   block_in_path: bool = False) -> RatingContext:
    """Check token and block: the block exists (422 ``block_id`` when a body names it, 404
    when ``block_in_path``: a URL naming no row) and belongs to a session the token's
    participant is in (404), that session is not over and the block's trials have all ended
    (409); returns the study version's item keys."""
    conn = session.connection()
    digest = hash_token(token)
    is_id = isinstance(block_id, int) and not isinstance(block_id, bool)
    row: Any = (conn.execute(_BY_TOKEN_AND_BLOCK, {"digest": digest, "block_id": block_id}) if is_id
           else conn.execute(_BY_TOKEN, {"digest": digest})).first()
    # found by equality on the digest; the constant-time compare of the stored digest stays
    # (no second hash of the token)
    if (row is None or not hmac.compare_digest(digest, row.token_hash)
            or row.withdrawn_at is not None):
        raise NotFound("unknown or expired participant link")
    if not is_id:
        raise Invalid("must be a block id", field="block_id")
    assert isinstance(block_id, int)
    if row.protocol is None:
        if block_in_path:
            raise NotFound(f"block {block_id} does not exist")
        raise Invalid(f"block {block_id} does not exist", field="block_id")
    if not row.in_session:
        raise NotFound(f"block {block_id} not found for this participant")
    if str(row.session_status) in _OVER:
        raise Conflict(SESSION_OVER)
    if row.open_trials:
        raise Conflict(RATE_AFTER_RUNS)
    keys = tuple(str(i["key"]) for i in row.protocol["rating_items"])
    return RatingContext(participant_id=int(row.id), participant_code=str(row.code),
                         block_id=block_id, item_keys=keys, study_id=int(row.study_id))


def _public(row: Any, code: str) -> RatingPublic:
    """A rating row of ``_RATING_COLS`` (a Core ``Row``) as its public model."""
    return RatingPublic(id=row.id, participant_code=code, block_id=row.block_id, item=row.item,
                        value=row.value, client_submission_id=row.client_submission_id,
                        submitted_at=row.submitted_at)


def _store(
    session: Session, ctx: RatingContext, *, item: str, value: int, cid: str
) -> tuple[RatingPublic, bool]:
    """Insert one rating (no commit) or return the existing one for ``cid``."""
    conn = session.connection()
    rows = conn.execute(_CID_OR_SAME_ITEM, {"cid": cid, "pid": ctx.participant_id,
                                            "block_id": ctx.block_id, "item": item}).all()
    existing = next((r for r in rows if r.client_submission_id == cid), None)
    if existing is not None:
        same = ((existing.participant_id, existing.block_id, existing.item, existing.value)
                == (ctx.participant_id, ctx.block_id, item, value))
        if not same:
            raise Conflict(f"client_submission_id {cid!r} was used for a different rating")
        return _public(existing, ctx.participant_code), False
    if rows:
        raise Conflict(f"{item!r} for block {ctx.block_id} is already rated")
    now = utcnow()
    values = {"participant_id": ctx.participant_id, "block_id": ctx.block_id, "item": item,
              "value": value, "client_submission_id": cid, "submitted_at": now,
              "utc_offset_min": local_utc_offset_min(now)}
    rid = int(conn.execute(_INSERT, values).scalar_one())
    audit.append(session=session, actor=f"participant:{ctx.participant_code}", entity="rating",
                 entity_id=rid, field="value",
                 new=audit.seal_value(session=session, entity="rating", entity_id=rid,
                                      value=value),
                 reason=f"block {ctx.block_id} item {item}",  # no value: see participants
                 study_id=ctx.study_id)
    return RatingPublic(id=rid, participant_code=ctx.participant_code, block_id=ctx.block_id,
                        item=item, value=value, client_submission_id=cid,
                        submitted_at=now), True


def submit_rating(*, session: Session, token: str, data: RatingCreate) -> tuple[RatingPublic, bool]:
    """Store one rating; returns ``(rating, created)`` (``created=False`` for a repeat)."""
    ctx = rating_context(session=session, token=token, block_id=data.block_id)
    if data.item not in ctx.item_keys:
        raise Invalid(f"unknown rating item {data.item!r}", field="item")
    value = parse_value(data.value)
    try:
        out = _store(session, ctx, item=data.item, value=value, cid=data.client_submission_id)
        session.commit()
    except IntegrityError:  # a concurrent writer on a non-SQLite back-end
        session.rollback()
        again = session.connection().execute(
            _BY_CID, {"cid": data.client_submission_id}).first()
        if again is None:
            raise
        return _public(again, ctx.participant_code), False
    return out


def submit_block_ratings(
    *, session: Session, token: str, block_id: object, values: Mapping[str, object],
    client_submission_id: str,
) -> list[RatingPublic]:
    """Store every item of one block at once (the rating form), all or nothing.

    ``values`` maps item key -> raw value (int or digit string); every study item is required
    (422 naming the missing item). Row ids are ``f"{client_submission_id}:{item}"``, so a
    resubmitted form stores nothing twice.
    """
    ctx = rating_context(session=session, token=token, block_id=block_id, block_in_path=True)
    keys = ctx.item_keys
    unknown = sorted(set(values) - set(keys))
    if unknown:
        raise Invalid(f"unknown rating item {unknown[0]!r}", field=unknown[0])
    missing = [k for k in keys if k not in values or values[k] in (None, "")]
    if missing:
        raise Invalid("a rating is required", field=missing[0])
    parsed = {k: parse_value(values[k], field=k) for k in keys}
    if not 8 <= len(client_submission_id) <= 64:
        raise Invalid("must be 8-64 characters", field="client_submission_id")
    out = [_store(session, ctx, item=k, value=v, cid=f"{client_submission_id}:{k}")[0]
           for k, v in parsed.items()]
    session.commit()
    return out


def count_ratings(*, session: Session, participant_id: int) -> int:
    """How many ratings are stored for this participant (all blocks)."""
    return int(session.exec(select(func.count()).select_from(Rating)
                       .where(Rating.participant_id == participant_id)).one())


def rated_items(*, session: Session, participant_id: int, block_id: int) -> dict[str, int]:
    """Item -> value already stored for this participant and block."""
    return {
        r.item: r.value
        for r in session.exec(select(Rating).where(Rating.participant_id == participant_id,
                                              Rating.block_id == block_id))
    }


def to_public(rating: Rating, code: str) -> RatingPublic:
    return RatingPublic(participant_code=code, **rating.model_dump(exclude={"participant_id",
                                                                              "utc_offset_min"}))


def list_ratings(*, session: Session, session_id: int | None = None) -> list[RatingPublic]:
    """Ratings (with participant codes) in id order, optionally of one session."""
    q = select(Rating, Participant.code).join(
        Participant, col(Participant.id) == col(Rating.participant_id))
    if session_id is not None:
        q = q.join(Block, col(Block.id) == col(Rating.block_id)).where(
            Block.session_id == session_id)
    return [to_public(r, code) for r, code in session.exec(q.order_by(col(Rating.id)))]
