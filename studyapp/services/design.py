"""Design validity: planner names, the planned sessions' balance, the warning before a session.

(The planner names of a protocol are checked against the registry when a study is created
or edited: :func:`studyapp.services.studies.check_protocol`.)
- :func:`planned_balance`: the balance (:func:`studyapp.schedule.balance_report`) of the
  planner orders of sessions ``0 .. sessions_planned - 1`` as the protocol would run them.
- :func:`start_warning`: before a session starts, the balance the study would end with if this
  session and the rest of the planned ones ran as planned (sessions already counted as they
  ran); a text saying what stays unbalanced, or None.
- :func:`planned_assignments`: the starting-position assignments of the groups that the
  planned sessions' trials use, per scenario: what the matching simulation runs.
- :func:`imbalance`: what is missing from a balance, in words ("edge-mpc first in 2 of 2
  planner orders").
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from sqlmodel import Session

from studyapp import schedule as sched
from studyapp.models import StudyProtocol
from studyapp.services import sessions as sessions_svc
from studyapp.services.studies import get_study


def planned_orders(protocol: StudyProtocol, cb_rows: Iterable[int]) -> list[tuple[str, ...]]:
    """The per-(session, scenario) planner orders the protocol gives counterbalancing rows
    ``cb_rows`` (one tuple of planner names per scenario of each row, in run order)."""
    return [order for row in cb_rows
            for order in sessions_svc.build_schedule(protocol, row).orders.values()]


def planned_balance(protocol: StudyProtocol,
                    n_sessions: int | None = None) -> sched.BalanceReport:
    """Balance of the first ``n_sessions`` sessions (default ``protocol.sessions_planned``)."""
    n = protocol.sessions_planned if n_sessions is None else n_sessions
    return sched.balance_report(planned_orders(protocol, range(n)))


def planned_assignments(protocol: StudyProtocol) -> dict[str, tuple[tuple[int, ...], ...]]:
    """Per scenario (lower case), every assignment ``a`` (group ``g`` at starting position
    ``a[g]``) that a trial of sessions ``0 .. sessions_planned - 1`` uses as the protocol would
    run them (:func:`studyapp.services.sessions.build_schedule`), sorted."""
    seen: dict[str, set[tuple[int, ...]]] = {}
    for row in range(protocol.sessions_planned):
        for block in sessions_svc.build_schedule(protocol, row).blocks:
            for trial in block.trials:
                seen.setdefault(block.scenario.lower(), set()).add(tuple(trial.positions))
    return {scenario: tuple(sorted(rows)) for scenario, rows in seen.items()}


def imbalance(conditions: Sequence[str], position_counts: dict[str, list[int]],
              sessions_to_balance: int | None) -> str:
    """What an unbalanced report lacks: which planner runs first how often, and how many
    scenario runs (session x scenario) would at least be needed to restore balance."""
    n_orders = sum(position_counts[c][0] for c in conditions if position_counts.get(c))
    firsts = ", ".join(f"{c} first in {position_counts[c][0]} of {n_orders}"
                       for c in conditions if position_counts.get(c))
    more = (f"; at least {sessions_to_balance} more scenario run(s) to balance"
            if sessions_to_balance else "")
    return f"planner orders: {firsts}{more}"


def projected_balance(*, session: Session, study_id: int) -> sched.BalanceReport:
    """The study's final balance if the next session and every further planned one run as
    planned: the counted sessions' orders as they ran, then the planned rows from the next
    counterbalancing row on, up to ``sessions_planned`` counted sessions (at least one)."""
    protocol = get_study(session=session, study_id=study_id).get_protocol()
    ran = sessions_svc.balance(session=session, study_id=study_id)
    orders: list[tuple[str, ...]] = []
    for s in sessions_svc.list_sessions(session=session, study_id=study_id):
        if s.status in sessions_svc.COUNTED:
            per: dict[str, list[str]] = {}
            for b in sessions_svc.session_blocks(session=session, session_id=s.id or 0):
                per.setdefault(b.scenario, []).append(b.condition)
            orders += [tuple(v) for v in per.values()]
    n_more = max(1, protocol.sessions_planned - ran.n_sessions)
    orders += planned_orders(protocol, range(ran.next_cb_row, ran.next_cb_row + n_more))
    return sched.balance_report(orders)


def start_warning(*, session: Session, study_id: int) -> str | None:
    """None when the study ends balanced after the planned sessions (this one included), else
    what stays unbalanced, for the console to show before the session starts."""
    protocol = get_study(session=session, study_id=study_id).get_protocol()
    rep = projected_balance(session=session, study_id=study_id)
    if rep.balanced:
        return None
    return (f"with {protocol.sessions_planned} planned session(s) the design ends unbalanced "
            f"({imbalance(rep.conditions, rep.position_counts, rep.sessions_to_balance)})")
