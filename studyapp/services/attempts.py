"""Trial attempts: every start of a trial is kept as its own row (:class:`TrialAttempt`).

:func:`studyapp.services.sessions.mark_trial` is the one writer (the console's Start / End /
Re-run and the robot runs all go through it): :func:`follow` is called there after the trial
changed, in the same transaction. The latest attempt mirrors the trial's status, outcome, notes
and end time; earlier attempts keep what they ended with.
"""

from __future__ import annotations

import datetime as dt

from sqlmodel import Session, col, select

from studyapp.models import Trial, TrialAttempt, TrialStatus, local_utc_offset_min


def list_attempts(*, session: Session, trial_ids: list[int]) -> list[TrialAttempt]:
    """The attempts of ``trial_ids``, by trial then attempt number."""
    if not trial_ids:
        return []
    return list(session.exec(select(TrialAttempt).where(col(TrialAttempt.trial_id).in_(trial_ids))
                             .order_by(col(TrialAttempt.trial_id), col(TrialAttempt.attempt))))


def follow(session: Session, trial: Trial, *, started: bool, now: dt.datetime) -> TrialAttempt:
    """Record ``trial``'s change in its attempts (no commit): ``started`` opens attempt n + 1
    at ``now``; otherwise the latest attempt takes the trial's state (a trial marked without a
    start gets its first attempt here, with no start time)."""
    latest = session.exec(select(TrialAttempt).where(TrialAttempt.trial_id == trial.id)
                          .order_by(col(TrialAttempt.attempt).desc())).first()
    if started or latest is None:
        latest = TrialAttempt(trial_id=trial.id or 0, session_id=trial.session_id,
                              attempt=(latest.attempt if latest else 0) + 1,
                              started_at=now if started else None)
    latest.status = trial.status
    latest.outcome = trial.outcome
    latest.notes = trial.notes
    latest.ended_at = None if trial.status is TrialStatus.running else trial.ended_at
    latest.utc_offset_min = local_utc_offset_min(now)
    session.add(latest)
    return latest
