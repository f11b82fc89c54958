"""Blinding on the robot pages (robot page, live view, replay), by the run sheet's rule.

The run sheet (:func:`studyapp.web.sessions.run_sheet`) shows a planner only as its blind code
("A"/"B") unless the experimenter asks for the names (``?blind=0``, "Show planner names
(experimenter only)"); ``?blind=1`` is the default, the view that may face participants. The
robot pages follow the same rule: :func:`blind_page` strips every planner name from a page's
context (planner, stand-in note, and any text that names a planner, such as an error or an
agent event, with the name replaced by "robot A"), so a blinded page cannot show one whatever
its template does.

Start positions are shown as who stands where, as on the run sheet
(:func:`studyapp.web.views.run_sheet_rows`): the position names of
:data:`studyapp.schedule.SCENARIO_POSITIONS` with the group standing there, e.g.
"left, front: group 1 · left, back: group 3 · right: group 2".
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from sqlmodel import Session

from studyapp.services import sessions as sessions_svc
from studyapp.services.studies import get_study

__all__ = ["TrialLabel", "blind_page", "redact", "session_labels", "trial_label"]


@dataclass(frozen=True)
class TrialLabel:
    """What a robot page shows of a trial besides its planner: the blind ``code`` of its
    block, its ``scenario`` and ``positions`` (who stands where)."""

    code: str
    scenario: str
    positions: str


def session_labels(*, session: Session, session_id: int) -> dict[int, TrialLabel]:
    """Trial id -> :class:`TrialLabel` for every trial of the session (the run sheet's rows)."""
    from studyapp.web.views import run_sheet_rows  # the run sheet's rule, one home

    study_session = sessions_svc.get_session(session=session, session_id=session_id)
    detail = sessions_svc.session_detail(session=session, session_id=session_id)
    n_groups = get_study(session=session, study_id=study_session.study_id).get_protocol().n_groups
    return {
        r.trial_id: TrialLabel(
            code=r.code, scenario=r.scenario,
            positions=" · ".join(f"{c.label}: group {c.group}" for c in r.positions))
        for r in run_sheet_rows(detail, blind=True, n_groups=n_groups)
    }


def trial_label(*, session: Session, trial_id: int) -> TrialLabel:
    """The :class:`TrialLabel` of one trial."""
    trial = sessions_svc.get_trial(session=session, trial_id=trial_id)
    return session_labels(session=session, session_id=trial.session_id)[trial_id]


def redact(text: str | None, names: Iterable[str], code: str) -> str | None:
    """``text`` with every planner name of ``names`` (whole words, longest first) replaced by
    ``robot <code>``."""
    if not text:
        return text
    for name in sorted({n for n in names if n}, key=len, reverse=True):
        text = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])", f"robot {code}", text)
    return text


def _names(obj: Any) -> set[str]:
    """Planner names an object of a page carries (``planner``, ``planner_stand_in`` and a
    "stand-in: NAME" note)."""
    get = obj.get if isinstance(obj, Mapping) else lambda k, d=None: getattr(obj, k, d)
    out = {str(get(k) or "") for k in ("planner", "planner_stand_in")}
    note = str(get("planner_note", "") or "")
    if note.startswith("stand-in: "):
        out.add(note.removeprefix("stand-in: "))
    return {n for n in out if n}


def _blind_row(row: Any, names: set[str]) -> Any:
    code = str(getattr(row, "code", "") or "?")
    changes: dict[str, Any] = {k: "" for k in ("planner", "planner_note")
                               if isinstance(getattr(row, k, None), str)}
    if isinstance(getattr(row, "error", None), str):
        changes["error"] = redact(row.error, names, code)
    return dataclasses.replace(row, **changes)


def blind_page(page: Any, *, blind: bool, extra_names: Iterable[str] = ()) -> Any:
    """``page`` with ``blind`` set; when blind, with no planner name left in it: the
    ``planner`` and ``planner_note`` of its runs (``run``, ``live``, ``runs``) and trials
    (``trials``, ``next_trial``) emptied, their errors and the page's ``error`` redacted
    (:func:`redact`, by the names they carried and ``extra_names``)."""
    if not blind:
        return dataclasses.replace(page, blind=False)
    rows = [r for k in ("run", "live") if (r := getattr(page, k, None)) is not None]
    many = {k: list(getattr(page, k, None) or []) for k in ("runs", "trials")
            if hasattr(page, k)}
    nxt = getattr(page, "next_trial", None)
    names = set(extra_names)
    for r in [*rows, *(x for v in many.values() for x in v), *([nxt] if nxt else [])]:
        names |= _names(r)
    changes: dict[str, Any] = {"blind": True}
    for k in ("run", "live"):
        if getattr(page, k, None) is not None:
            changes[k] = _blind_row(getattr(page, k), names)
    for k, v in many.items():
        changes[k] = [_blind_row(r, names) for r in v]
    if isinstance(nxt, dict):
        changes["next_trial"] = {**nxt, "planner": ""}
    if isinstance(getattr(page, "error", None), str):
        changes["error"] = redact(page.error, names, "?")
    return dataclasses.replace(page, **changes)


def run_names(*, session: Session, run_pk: int) -> tuple[set[str], str]:
    """(planner names a run's texts may carry, its trial's blind code): for the live stream
    and the replay log of a blinded page."""
    from studyapp.services.robot import get_run

    run = get_run(session=session, run_pk=run_pk)
    names = {n for n in (run.planner, run.planner_stand_in) if n}
    return names, trial_label(session=session, trial_id=run.trial_id).code


def blind_frame(frame: dict[str, Any], names: Iterable[str], code: str) -> dict[str, Any]:
    """A live-stream / replay-log frame with the planner names of its ``error`` and of its
    events' ``detail`` (the agent's "start" event names the planner) redacted."""
    names = set(names)
    out = {**frame, "error": redact(frame.get("error"), names, code)}
    if "events" in frame:
        out["events"] = [{**e, "detail": redact(e.get("detail"), names, code)}
                         for e in frame["events"]]
    return out
