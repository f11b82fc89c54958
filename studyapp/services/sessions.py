"""Study sessions: start (row, groups, blocks, trials), status, trials, balance.

Counterbalancing row: a new session of a study takes ``cb_row = number of sessions already
created for that study (every version, every status)``; a no-show keeps its row and the next
session takes the next one. The row is the ``session_index`` of
:func:`studyapp.schedule.paper_schedule` / :func:`~studyapp.schedule.williams_schedule`, which
turn it (with the protocol's seed) into the block order, blind codes and starting positions.
"""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func
from sqlmodel import Session, col, select

from studyapp import schedule as sched
from studyapp.errors import Conflict, Invalid
from studyapp.models import (
    BalancePublic,
    Block,
    BlockDetail,
    BlockProgress,
    BlockPublic,
    GroupMember,
    GroupPublic,
    PairCount,
    Participant,
    ParticipantProgress,
    Rating,
    SessionCreate,
    SessionDetail,
    SessionPublic,
    SessionStatus,
    SessionUpdate,
    Study,
    StudyProtocol,
    StudySession,
    Trial,
    TrialOutcome,
    TrialPublic,
    TrialStatus,
    TrialUpdate,
    local_utc_offset_min,
    utcnow,
)
from studyapp.models import SessionGroup as GroupRow
from studyapp.services import attempts, audit
from studyapp.services.common import get_or_404, set_audited
from studyapp.services.studies import freeze, get_study

#: trial statuses that count as marked (the trial ran, or was given up)
MARKED = (TrialStatus.completed, TrialStatus.aborted)
#: statuses that count for balance (a no-show or aborted session ran no complete design)
COUNTED = (SessionStatus.scheduled, SessionStatus.running, SessionStatus.completed)
_SESSION_MOVES: dict[SessionStatus, set[SessionStatus]] = {
    SessionStatus.scheduled: {SessionStatus.running, SessionStatus.no_show,
                              SessionStatus.aborted},
    SessionStatus.running: {SessionStatus.completed, SessionStatus.aborted},
    SessionStatus.completed: set(),
    SessionStatus.no_show: set(),
    SessionStatus.aborted: set(),
}
_TRIAL_MOVES: dict[TrialStatus, set[TrialStatus]] = {
    # scheduled -> completed: a run sheet filled in after the trial (no "start" click)
    TrialStatus.scheduled: {TrialStatus.running, TrialStatus.completed, TrialStatus.aborted},
    TrialStatus.running: {TrialStatus.completed, TrialStatus.aborted, TrialStatus.interrupted},
    TrialStatus.interrupted: {TrialStatus.running, TrialStatus.aborted},
    TrialStatus.completed: set(),
    # aborted -> running: a re-run as a new robot attempt (studyapp.services.robot)
    TrialStatus.aborted: {TrialStatus.running},
}


def build_schedule(protocol: StudyProtocol, cb_row: int) -> sched.Schedule:
    """The session plan for counterbalancing row ``cb_row`` (pure; see module doc)."""
    common = {"session_index": cb_row, "scenarios": protocol.scenarios,
              "conditions": protocol.conditions, "trials_per_block": protocol.trials_per_block,
              "n_groups": protocol.n_groups, "seed": protocol.seed}
    try:
        if protocol.counterbalancing == "paper":
            return sched.paper_schedule(**common, flip=protocol.flip)  # type: ignore[arg-type]
        return sched.williams_schedule(**common)  # type: ignore[arg-type]
    except sched.ScheduleError as exc:
        raise Invalid(str(exc), field="protocol") from exc


def _study_ids(session: Session, key: str) -> list[int]:
    return [i for i in session.exec(select(Study.id).where(Study.key == key)) if i is not None]


def next_cb_row(*, session: Session, study_id: int) -> int:
    """The counterbalancing row the next session of this study (any version) gets."""
    study = get_study(session=session, study_id=study_id)
    ids = _study_ids(session, study.key)
    return int(
        session.exec(
            select(func.count()).select_from(StudySession).where(
                col(StudySession.study_id).in_(ids)
            )
        ).one()
    )


def _check_groups(
    session: Session, study: Study, protocol: StudyProtocol, groups: Sequence[Sequence[int]]
) -> list[list[Participant]]:
    if len(groups) != protocol.n_groups or any(len(g) != protocol.group_size for g in groups):
        raise Invalid(
            f"need {protocol.n_groups} groups of {protocol.group_size} participant ids",
            field="groups",
        )
    flat = [pid for g in groups for pid in g]
    if len(set(flat)) != len(flat):
        raise Invalid("a participant appears twice", field="groups")
    keys = set(_study_ids(session, study.key))
    found = {p.id: p for p in session.exec(
        select(Participant).where(col(Participant.id).in_(flat)))}
    out: list[list[Participant]] = []
    for g in groups:
        row = []
        for pid in g:
            p = found.get(pid)
            if p is None:
                raise Invalid(f"participant {pid} not found", field="groups")
            if p.study_id not in keys:
                raise Invalid(f"participant {p.code} belongs to another study", field="groups")
            if p.withdrawn_at is not None:
                raise Invalid(f"participant {p.code} has withdrawn", field="groups")
            row.append(p)
        out.append(row)
    busy = _in_counted_session(session, flat)
    if busy:
        raise Conflict(f"already in a session: "
                       f"{', '.join(sorted(p.code for p in found.values() if p.id in busy))}")
    return out


def _in_counted_session(session: Session, participant_ids: Sequence[int] | None = None,
                        ) -> set[int]:
    """Ids of the participants (of ``participant_ids``, or all) already in a counted session
    (scheduled, running or completed): they cannot join another."""
    q = (select(GroupMember.participant_id)
         .join(StudySession, col(StudySession.id) == col(GroupMember.session_id))
         .where(col(StudySession.status).in_(COUNTED)))
    if participant_ids is not None:
        q = q.where(col(GroupMember.participant_id).in_(participant_ids))
    return set(session.exec(q).all())


def joinable_participants(*, session: Session, study_id: int) -> list[Participant]:
    """The participants of the study (all its versions) who can join a new session: not
    withdrawn and in no counted session; the rule :func:`start_session` enforces."""
    study = get_study(session=session, study_id=study_id)
    people = session.exec(
        select(Participant)
        .where(col(Participant.study_id).in_(_study_ids(session, study.key)),
               col(Participant.withdrawn_at).is_(None))
        .order_by(col(Participant.id))).all()
    busy = _in_counted_session(session, [p.id for p in people if p.id is not None])
    return [p for p in people if p.id not in busy]


def start_session(*, session: Session, data: SessionCreate, actor: str) -> StudySession:
    """Create a session with its groups, blocks and trials in one transaction.

    Takes the next counterbalancing row, freezes the study version, status ``scheduled``.
    """
    study = get_study(session=session, study_id=data.study_id)
    protocol = study.get_protocol()
    members = _check_groups(session, study, protocol, data.groups)
    cb_row = next_cb_row(session=session, study_id=study.id or 0)
    plan = build_schedule(protocol, cb_row)
    now = utcnow()
    study_session = StudySession(
        study_id=study.id or 0,
        session_date=data.session_date,
        notes=data.notes,
        cb_row=cb_row,
        status=SessionStatus.scheduled,
        created_at=now,
        utc_offset_min=local_utc_offset_min(now),
    )
    session.add(study_session)
    session.flush()
    sid = study_session.id or 0
    for gi, group in enumerate(members):
        grow = GroupRow(session_id=sid, index=gi, label=chr(ord("A") + gi))
        session.add(grow)
        session.flush()
        for p in group:
            session.add(GroupMember(group_id=grow.id or 0, participant_id=p.id or 0,
                                    session_id=sid))
    for b in plan.blocks:
        block = Block(session_id=sid, order=b.index, scenario=b.scenario,
                      condition=b.condition, code=b.code)
        session.add(block)
        session.flush()
        for t in b.trials:
            session.add(Trial(block_id=block.id or 0, session_id=sid, seq=t.index,
                         repetition=t.trial_in_block, start_positions=list(t.positions)))
    freeze(session=session, study=study, actor=actor)
    audit.append(session=session, actor=actor, entity="session", entity_id=sid, field="*",
                 new={"study_id": study.id, "version": study.version, "cb_row": cb_row,
                      "date": data.session_date.isoformat(),
                      "groups": [[p.code for p in g] for g in members]})
    session.commit()
    return study_session


def get_session(*, session: Session, session_id: int) -> StudySession:
    return get_or_404(session, StudySession, session_id, "session")


def list_sessions(*, session: Session, study_id: int | None = None) -> list[StudySession]:
    """Sessions by id; ``study_id`` selects all versions of that study."""
    q = select(StudySession)
    if study_id is not None:
        study = get_study(session=session, study_id=study_id)
        q = q.where(col(StudySession.study_id).in_(_study_ids(session, study.key)))
    return list(session.exec(q.order_by(col(StudySession.id))))


def session_blocks(*, session: Session, session_id: int) -> list[Block]:
    return list(session.exec(select(Block).where(Block.session_id == session_id)
                        .order_by(col(Block.order))))


def session_detail(*, session: Session, session_id: int) -> SessionDetail:
    """The session with its groups (participant codes) and blocks with trials."""
    s = get_session(session=session, session_id=session_id)
    groups = []
    for g in session.exec(select(GroupRow).where(GroupRow.session_id == session_id)
                     .order_by(col(GroupRow.index))):
        codes = session.exec(
            select(Participant.code)
            .join(GroupMember, col(GroupMember.participant_id) == col(Participant.id))
            .where(GroupMember.group_id == g.id)
            .order_by(col(Participant.code))
        ).all()
        groups.append(GroupPublic(id=g.id or 0, index=g.index, label=g.label,
                                  participant_codes=list(codes)))
    trials = list(session.exec(select(Trial).where(Trial.session_id == session_id)
                          .order_by(col(Trial.seq))))
    blocks = [
        BlockDetail(
            **BlockPublic.model_validate(b).model_dump(),
            trials=[TrialPublic.model_validate(t) for t in trials if t.block_id == b.id],
        )
        for b in session_blocks(session=session, session_id=session_id)
    ]
    return SessionDetail(**SessionPublic.model_validate(s).model_dump(), groups=groups,
                         blocks=blocks)


def update_session(
    *, session: Session, session_id: int, data: SessionUpdate, actor: str
) -> StudySession:
    """Change status (scheduled -> running|no_show|aborted, running -> completed|aborted)
    and/or notes; 409 on an impossible move. Ending a session (completed, aborted) while
    trials are unmarked needs ``data.confirm_unmarked`` (409 otherwise) and a ``reason``
    (422 on ``reason``)."""
    s = get_session(session=session, session_id=session_id)
    now = utcnow()
    if data.status is not None and data.status != s.status:
        if data.status not in _SESSION_MOVES[s.status]:
            raise Conflict(f"session {s.id} is {s.status.value}; cannot become "
                           f"{data.status.value}")
        unmarked = unmarked_trials(session=session, session_id=s.id or 0)
        if data.status in (SessionStatus.completed, SessionStatus.aborted) and unmarked:
            if not data.confirm_unmarked:
                raise Conflict(f"{unmarked} trial(s) of session {s.id} are not marked: "
                               "confirm ending with unmarked trials and say why")
            if not data.reason.strip():
                raise Invalid("say why the session ends with unmarked trials", field="reason")
        audit.append(session=session, actor=actor, entity="session", entity_id=s.id, field="status",
                     old=s.status.value, new=data.status.value, reason=data.reason)
        if data.status is SessionStatus.running:
            s.started_at = now
        elif data.status in (SessionStatus.completed, SessionStatus.aborted):
            s.ended_at = now
        s.status = data.status
    if data.notes is not None:
        set_audited(session, s, entity="session", field="notes", value=data.notes, actor=actor,
                    reason=data.reason)
    session.add(s)
    session.commit()
    return s


def unmarked_trials(*, session: Session, session_id: int) -> int:
    """How many trials of the session are neither completed nor aborted."""
    return int(session.exec(select(func.count()).select_from(Trial).where(
        Trial.session_id == session_id, col(Trial.status).not_in(MARKED))).one())


def reopen_session(*, session: Session, session_id: int, reason: str, actor: str) -> StudySession:
    """An ended session (completed or aborted) back to ``running`` (the caller checks that an
    admin asks); the reason is required (422 on ``reason``) and audited; 409 otherwise."""
    s = get_session(session=session, session_id=session_id)
    if s.status not in (SessionStatus.completed, SessionStatus.aborted):
        raise Conflict(f"session {s.id} is {s.status.value}; only an ended session reopens")
    if not reason.strip():
        raise Invalid("say why the session reopens (it is audited)", field="reason")
    audit.append(session=session, actor=actor, entity="session", entity_id=s.id, field="status",
                 old=s.status.value, new=SessionStatus.running.value,
                 reason=f"reopened: {reason}")
    audit.append(session=session, actor=actor, entity="session", entity_id=s.id,
                 field="ended_at", old=s.ended_at.isoformat() if s.ended_at else None, new=None,
                 reason="reopened")
    s.status, s.ended_at = SessionStatus.running, None
    session.add(s)
    session.commit()
    return s


def get_trial(*, session: Session, trial_id: int) -> Trial:
    return get_or_404(session, Trial, trial_id, "trial")


def check_trial_move(*, session: Session, trial: Trial, status: TrialStatus) -> StudySession:
    """The rules of :func:`mark_trial` for moving ``trial`` to ``status``, checked without
    writing (409 on a bad move: the session not scheduled/running, a move the trial's status
    does not allow, a second running trial in the session); the trial's session. The robot
    service checks them before it asks the agent to drive."""
    s = get_session(session=session, session_id=trial.session_id)
    if s.status not in (SessionStatus.scheduled, SessionStatus.running):
        raise Conflict(f"session {s.id} is {s.status.value}")
    if status != trial.status:
        if status not in _TRIAL_MOVES[trial.status]:
            raise Conflict(f"trial {trial.id} is {trial.status.value}; cannot become "
                           f"{status.value}")
        if status is TrialStatus.running:
            other = session.exec(select(Trial.id).where(Trial.session_id == s.id,
                                                   Trial.status == TrialStatus.running)).first()
            if other is not None:
                raise Conflict(f"trial {other} of this session is still running")
    return s


def mark_trial(*, session: Session, trial_id: int, data: TrialUpdate, actor: str) -> Trial:
    """Move a trial (scheduled -> running|completed|aborted, running ->
    completed|aborted|interrupted, interrupted -> running|aborted); running or completing a
    trial starts a scheduled session. 409 on a bad move; one running trial per session.
    On a marked trial (completed, aborted) that keeps its status, a change of outcome or
    notes needs ``data.reason`` (422 on ``reason``).

    Start and end times are real: ``running`` records the start (a re-run of an aborted or
    interrupted trial starts a new attempt and clears the trial's outcome and notes, audited;
    the earlier attempt keeps them, :mod:`studyapp.services.attempts`); every other move
    records the end."""
    t = get_trial(session=session, trial_id=trial_id)
    s = check_trial_move(session=session, trial=t, status=data.status)
    now = utcnow()
    started = data.status is TrialStatus.running and data.status != t.status
    if data.status != t.status:
        if data.status is TrialStatus.running:
            if t.status is not TrialStatus.scheduled:  # a re-run: the attempt before keeps them
                if t.outcome is not None:
                    audit.append(session=session, actor=actor, entity="trial", entity_id=t.id,
                                 field="outcome", old=t.outcome.value, new=None,
                                 reason=f"re-run after {t.status.value}")
                    t.outcome = None
                set_audited(session, t, entity="trial", field="notes", value="", actor=actor,
                            reason=f"re-run after {t.status.value}")
            t.started_at, t.ended_at = now, None
        else:
            t.ended_at = now
        if s.status is SessionStatus.scheduled and data.status in (TrialStatus.running,
                                                                   TrialStatus.completed):
            audit.append(session=session, actor=actor, entity="session", entity_id=s.id,
                         field="status", old=s.status.value, new="running",
                         reason=f"trial {t.id} {data.status.value}")
            s.status, s.started_at = SessionStatus.running, now
            session.add(s)
        audit.append(session=session, actor=actor, entity="trial", entity_id=t.id, field="status",
                     old=t.status.value, new=data.status.value, reason=data.reason)
        t.status = data.status
        t.utc_offset_min = local_utc_offset_min(now)
    elif t.status in MARKED and not data.reason and (
            (data.outcome is not None and data.outcome != t.outcome)
            or (data.notes is not None and data.notes != t.notes)):
        raise Invalid("say why a marked trial changes", field="reason")
    if data.outcome is not None and data.outcome != t.outcome:
        audit.append(session=session, actor=actor, entity="trial", entity_id=t.id, field="outcome",
                     old=t.outcome.value if t.outcome else None, new=data.outcome.value,
                     reason=data.reason)
        t.outcome = data.outcome
    if data.notes is not None:
        set_audited(session, t, entity="trial", field="notes", value=data.notes, actor=actor,
                    reason=data.reason)
    session.add(t)
    session.flush()
    attempts.follow(session, t, started=started, now=now)
    session.commit()
    return t


def record_trial_outcome(
    *, session: Session, trial_id: int, status: TrialStatus, outcome: TrialOutcome | None,
    notes: str, reason: str, actor: str,
) -> Trial:
    """The run sheet's manual outcome of a trial, in one step (one audit row per change).

    An unmarked trial (scheduled, running, interrupted) becomes ``status``, completed or
    aborted (422 on ``status`` otherwise), with an ``outcome`` (422 on ``outcome`` without
    one): the console's "End". A trial already marked keeps its status; its
    outcome and notes change only with a ``reason`` (422 on ``reason``, see
    :func:`mark_trial`).
    """
    if status not in MARKED:
        raise Invalid("completed or aborted", field="status")
    t = get_trial(session=session, trial_id=trial_id)
    if t.status in MARKED:
        status = t.status
    elif outcome is None:
        raise Invalid("choose the trial's outcome", field="outcome")
    return mark_trial(session=session, trial_id=trial_id, actor=actor,
                      data=TrialUpdate(status=status, outcome=outcome, notes=notes,
                                       reason=reason))


def participant_session(*, session: Session, participant_id: int) -> StudySession | None:
    """The participant's current (counted) session, if any."""
    return session.exec(
        select(StudySession)
        .join(GroupMember, col(GroupMember.session_id) == col(StudySession.id))
        .where(GroupMember.participant_id == participant_id,
               col(StudySession.status).in_(COUNTED))
        .order_by(col(StudySession.id).desc())
    ).first()


def session_progress(*, session: Session, session_id: int) -> list[ParticipantProgress]:
    """Per participant (group order, then code): the items rated in each block, in order."""
    s = get_session(session=session, session_id=session_id)
    keys = get_study(session=session, study_id=s.study_id).get_protocol().item_keys
    blocks = session_blocks(session=session, session_id=session_id)
    rated: dict[tuple[int, int], set[str]] = {}
    for pid, bid, item in session.exec(
        select(Rating.participant_id, Rating.block_id, Rating.item)
        .join(Block, col(Block.id) == col(Rating.block_id))
        .where(Block.session_id == session_id)
    ):
        rated.setdefault((pid, bid), set()).add(item)
    out = []
    for p, label in session.exec(
        select(Participant, GroupRow.label)
        .join(GroupMember, col(GroupMember.participant_id) == col(Participant.id))
        .join(GroupRow, col(GroupRow.id) == col(GroupMember.group_id))
        .where(GroupMember.session_id == session_id)
        .order_by(col(GroupRow.index), col(Participant.code))
    ):
        cells = []
        for b in blocks:
            items = rated.get((p.id or 0, b.id or 0), set())
            cells.append(BlockProgress(block_id=b.id or 0, order=b.order,
                                       rated_items=sorted(items),
                                       complete=set(keys) <= items))
        out.append(ParticipantProgress(
            participant_id=p.id or 0, participant_code=p.code, group_label=label,
            withdrawn=p.withdrawn_at is not None, blocks=cells,
            blocks_complete=sum(c.complete for c in cells)))
    return out


def balance(*, session: Session, study_id: int) -> BalancePublic:
    """Planner-order balance over the study's counted sessions so far."""
    study = get_study(session=session, study_id=study_id)
    sessions = [s for s in list_sessions(session=session, study_id=study_id) if s.status in COUNTED]
    orders: list[list[str]] = []
    for s in sessions:
        per: dict[str, list[str]] = {}
        for b in session_blocks(session=session, session_id=s.id or 0):
            per.setdefault(b.scenario, []).append(b.condition)
        orders.extend(per.values())
    rep = sched.balance_report(orders)
    return BalancePublic(
        study_key=study.key,
        n_sessions=len(sessions),
        n_sequences=rep.n_sequences,
        next_cb_row=next_cb_row(session=session, study_id=study_id),
        position_counts=rep.position_counts,
        pair_counts=[PairCount(first=a, then=b, count=c) for (a, b), c in
                     sorted(rep.pair_counts.items())],
        balanced=rep.balanced,
        sessions_to_balance=rep.sessions_to_balance,
    )
