"""Parsing console forms into the backend's request models (errors keyed by field name)."""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import TypeVar

from pydantic import ValidationError
from starlette.datastructures import FormData

from studyapp.errors import FormError
from studyapp.models import (
    DEFAULT_DEMOGRAPHICS,
    DemographicItem,
    ExperimenterCreate,
    RatingItem,
    StudyCreate,
    StudyProtocol,
    StudyUpdate,
    is_db_id,
    paper_protocol,
)
from studyapp.models.robot import RobotSettingsUpdate
from studyapp.web.pages import StudyFormValues

E = TypeVar("E", bound=StrEnum)


def text(form: FormData, name: str, default: str = "") -> str:
    value = form.get(name)
    return value.strip() if isinstance(value, str) else default


def _int(form: FormData, name: str, errors: dict[str, str], default: int = 0) -> int:
    raw = text(form, name)
    try:
        return int(raw)
    except ValueError:
        errors[name] = f"a whole number is needed, got {raw!r}"
        return default


def _names(raw: str) -> list[str]:
    return [s.strip() for s in raw.split(",") if s.strip()]


def study_values(form: FormData) -> StudyFormValues:
    """The submitted values as typed back into the form (ints best-effort)."""
    errors: dict[str, str] = {}
    return StudyFormValues(
        name=text(form, "name"),
        description=text(form, "description"),
        scenarios=text(form, "scenarios"),
        conditions=text(form, "conditions"),
        trials_per_block=_int(form, "trials_per_block", errors, 3),
        n_groups=_int(form, "n_groups", errors, 3),
        group_size=_int(form, "group_size", errors, 2),
        counterbalancing=text(form, "counterbalancing", "paper") or "paper",
        flip=text(form, "flip") or "within_session",
        seed=_int(form, "seed", errors, 0),
        sessions_planned=_int(form, "sessions_planned", errors, 1),
        demographics=text(form, "demographics"),
        reason=text(form, "reason"),
    )


def demographics_text(items: list[DemographicItem] | tuple[DemographicItem, ...]) -> str:
    """Demographic items as the study form writes them: ``key | question | a, b, c`` lines."""
    return "\n".join(f"{d.key} | {d.label} | {', '.join(d.choices)}" for d in items)


def parse_demographics(raw: str) -> list[dict[str, object]]:
    """The study form's demographics lines (``key | question | choice, choice``) as item
    dicts; :class:`FormError` on ``demographics`` naming the line that does not parse."""
    out: list[dict[str, object]] = []
    for n, line in enumerate(raw.splitlines(), start=1):
        if not line.strip():
            continue
        parts = [p.strip() for p in line.split("|")]
        if len(parts) != 3 or not all(parts):
            raise FormError({"demographics": f"line {n}: expected key | question | choices"})
        out.append({"key": parts[0], "label": parts[1], "choices": _names(parts[2])})
    return out


def values_from_protocol(name: str, description: str, p: StudyProtocol) -> StudyFormValues:
    return StudyFormValues(
        name=name,
        description=description,
        scenarios=", ".join(p.scenarios),
        conditions=", ".join(p.conditions),
        trials_per_block=p.trials_per_block,
        n_groups=p.n_groups,
        group_size=p.group_size,
        counterbalancing=p.counterbalancing,
        flip=p.flip,
        seed=p.seed,
        sessions_planned=p.sessions_planned,
        demographics=demographics_text(p.demographics),
    )


def _pydantic_errors(exc: ValidationError, errors: dict[str, str]) -> None:
    for e in exc.errors():
        loc = [str(x) for x in e.get("loc", ()) if x not in ("body", "protocol")]
        key = loc[0] if loc else "form"
        errors.setdefault(key, e.get("msg", "invalid"))


def parse_protocol(
    form: FormData, *, rating_items: list[RatingItem] | None = None
) -> StudyProtocol:
    """The protocol from the study form; rating items kept (default: the paper's)."""
    errors: dict[str, str] = {}
    values = dict(
        scenarios=_names(text(form, "scenarios")),
        conditions=_names(text(form, "conditions")),
        trials_per_block=_int(form, "trials_per_block", errors),
        n_groups=_int(form, "n_groups", errors),
        group_size=_int(form, "group_size", errors),
        counterbalancing=text(form, "counterbalancing", "paper") or "paper",
        flip=text(form, "flip") or "within_session",
        seed=_int(form, "seed", errors),
        sessions_planned=_int(form, "sessions_planned", errors, 1) if text(
            form, "sessions_planned") else 1,
        demographics=(parse_demographics(text(form, "demographics"))
                      if "demographics" in form else list(DEFAULT_DEMOGRAPHICS)),
        rating_items=rating_items if rating_items is not None else paper_protocol().rating_items,
    )
    if errors:
        raise FormError(errors)
    try:
        return StudyProtocol.model_validate(values)
    except ValidationError as exc:
        _pydantic_errors(exc, errors)
        raise FormError(errors) from exc


def parse_study_create(form: FormData) -> StudyCreate:
    protocol = parse_protocol(form)
    try:
        return StudyCreate(
            name=text(form, "name"), description=text(form, "description"), protocol=protocol
        )
    except ValidationError as exc:
        errors: dict[str, str] = {}
        _pydantic_errors(exc, errors)
        raise FormError(errors) from exc


def parse_study_update(form: FormData, *, current: StudyProtocol) -> StudyUpdate:
    protocol = parse_protocol(form, rating_items=list(current.rating_items))
    reason = text(form, "reason")
    if not reason:
        raise FormError({"reason": "say why the study changes (it is audited)"})
    try:
        return StudyUpdate(
            name=text(form, "name"),
            description=text(form, "description"),
            protocol=protocol,
            reason=reason,
        )
    except ValidationError as exc:
        errors: dict[str, str] = {}
        _pydantic_errors(exc, errors)
        raise FormError(errors) from exc


def parse_robot_settings(form: FormData) -> RobotSettingsUpdate:
    """The robot settings form: an empty token keeps the stored one; a field the model refuses
    (an address or token too long) is a :class:`FormError` naming it (the page shows it, 422)."""
    try:
        return RobotSettingsUpdate(agent_url=text(form, "agent_url") or "-",
                                   token=text(form, "token") or None)
    except ValidationError as exc:
        errors: dict[str, str] = {}
        _pydantic_errors(exc, errors)
        raise FormError(errors) from exc


def parse_groups(form: FormData, *, participant_ids: list[int], n_groups: int) -> list[list[int]]:
    """``group_<participant id>`` selects -> the list of member ids per group."""
    groups: list[list[int]] = [[] for _ in range(n_groups)]
    for pid in participant_ids:
        raw = text(form, f"group_{pid}")
        if raw == "":
            continue
        try:
            g = int(raw)
        except ValueError as exc:
            raise FormError({f"group_{pid}": f"not a group: {raw!r}"}) from exc
        if not 0 <= g < n_groups:
            raise FormError({f"group_{pid}": f"group must be 0..{n_groups - 1}"})
        groups[g].append(pid)
    return groups


def parse_date(form: FormData, name: str = "session_date") -> dt.date:
    raw = text(form, name)
    if not raw:
        return dt.date.today()
    try:
        return dt.date.fromisoformat(raw)
    except ValueError as exc:
        raise FormError({name: f"expected YYYY-MM-DD, got {raw!r}"}) from exc


def parse_account_create(form: FormData) -> ExperimenterCreate:
    """The accounts page's new-account form (username, password, role); :class:`FormError`
    keyed by field."""
    try:
        return ExperimenterCreate(username=text(form, "username"),
                                  password=str(form.get("password") or ""),
                                  role=text(form, "role") or "experimenter")  # type: ignore[arg-type]
    except ValidationError as exc:
        errors: dict[str, str] = {}
        _pydantic_errors(exc, errors)
        raise FormError(errors) from exc


def parse_choice(form: FormData, name: str, enum: type[E]) -> E:
    """One of ``enum``'s values from the form field ``name``; :class:`FormError` otherwise."""
    raw = text(form, name)
    try:
        return enum(raw)
    except ValueError as exc:
        allowed = ", ".join(e.value for e in enum)
        raise FormError({name: f"one of {allowed}, got {raw!r}"}) from exc


def parse_id(form: FormData, name: str) -> int:
    """A row id (:data:`studyapp.models.DbId`: 1 .. 2^63 - 1) from the form field ``name``;
    :class:`FormError` otherwise."""
    raw = text(form, name)
    if not raw.isdigit() or len(raw) > 19 or not is_db_id(int(raw)):
        raise FormError({name: f"an id is needed, got {raw!r}"})
    return int(raw)
