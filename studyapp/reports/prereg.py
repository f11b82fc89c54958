"""The pre-registration document of a study, generated from its definition
(``crowdnav report prereg --db URL --study ID --out prereg.html|prereg.md``).

Everything in it comes from the study's protocol, the study app's own design services and,
when the study has ratings, its pilot data: the hypotheses (one per scenario x item, the two
planners of :func:`studyapp.reports.study.compared_conditions`, two-sided), the within-subject
design, the counterbalancing plan the design service gives the planned sessions
(:func:`studyapp.services.design.planned_balance`) and whether it is balanced, the measures
(rating items with their anchors, the trial outcomes, the robot-run metrics), the analysis plan
(exact Wilcoxon signed-rank, matched-pairs rank-biserial, Holm over the family, alpha, what the
planned n allows) and, with pilot ratings, the sample-size justification
(:mod:`studyapp.reports.power`). One context (:class:`PreregContext`) feeds the HTML and the
Markdown template alike.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlmodel import Session

from analysis.errors import AnalysisError
from analysis.report.render import render
from analysis.stats.power import FAMILY, PowerOptions
from studyapp.reports import reading
from studyapp.reports.power import Cohort, PowerPlan, family_label, plan_for_study, power_figure
from studyapp.reports.study import compared_conditions, smallest_p

#: unit tokens of the metric names (``step_ms_mean`` is in ms, ``path_length_m`` in m)
UNITS: tuple[str, ...] = ("s", "m", "ms")


@dataclass(frozen=True)
class Hypothesis:
    """H_k: on ``item`` in ``scenario``, ratings of ``a`` and ``b`` differ (two-sided)."""

    number: int
    scenario: str
    item: str
    a: str
    b: str

    @property
    def label(self) -> str:
        return family_label(self.scenario, self.item)


@dataclass(frozen=True)
class PlannedSession:
    """One planned session: its counterbalancing row and its blocks in run order
    (``(scenario, condition, blind code)``)."""

    cb_row: int
    blocks: tuple[tuple[str, str, str], ...]


@dataclass
class PreregContext:
    """What both templates show (see the module doc); ``power`` is None without pilot
    ratings (``power_note`` then says why)."""

    study: Any
    protocol: Any
    a: str
    b: str
    hypotheses: list[Hypothesis]
    n_planned: int
    trials_per_session: int
    sessions: list[PlannedSession]
    balance: Any
    imbalance: str
    outcomes: list[str]
    metrics: list[tuple[str, str]]
    alpha: float
    family_size: int
    smallest_p: float
    smallest_p_holm: float
    can_reject: bool
    power: PowerPlan | None
    power_note: str
    power_figure: str | None
    power_at_planned: list[dict[str, Any]]
    family: str
    created: str


def _metrics() -> list[tuple[str, str]]:
    from studyapp.models.robot import TrialMetrics

    out = []
    for name in TrialMetrics.model_fields:
        if name in ("run_pk", "n_samples"):
            continue
        unit = next((t for t in name.split("_")[1:] if t in UNITS), "")
        out.append((name, unit))
    return out


def prereg_context(*, session: Session, study_id: int, options: PowerOptions, seed: int = 0,
                   cohort: Cohort = "auto") -> PreregContext:
    """The pre-registration of study ``study_id`` (raises ``NotFound`` for an unknown id)."""
    from studyapp.models.common import TrialOutcome
    from studyapp.services import design
    from studyapp.services.sessions import build_schedule
    from studyapp.services.studies import get_study

    study = get_study(session=session, study_id=study_id)
    proto = study.get_protocol()
    a, b = compared_conditions(proto)
    hyps = [Hypothesis(i + 1, s, item, a, b) for i, (s, item) in
            enumerate((s, item) for s in proto.scenarios for item in proto.item_keys)]
    sessions = []
    for row in range(proto.sessions_planned):
        sch = build_schedule(proto, row)
        sessions.append(PlannedSession(row, tuple((bl.scenario, bl.condition, bl.code)
                                                  for bl in sch.blocks)))
    bal = design.planned_balance(proto)
    n = proto.n_participants * proto.sessions_planned
    k = len(hyps)
    power: PowerPlan | None = None
    note = ""
    try:
        power = plan_for_study(session=session, study_id=study_id, options=options, seed=seed,
                               cohort=cohort)
    except AnalysisError as exc:
        note = str(exc)
    at_planned = []
    if power is not None:
        for name in [*power.result.tests, FAMILY]:
            if options.n_min <= n <= options.n_max:
                row = power.result.power_at(name, n)
                at_planned.append({"test": name, "power": float(row["power"]),
                                   "ci_low": float(row["ci_low"]),
                                   "ci_high": float(row["ci_high"])})
    return PreregContext(
        study=study, protocol=proto, a=a, b=b, hypotheses=hyps, n_planned=n,
        trials_per_session=len(proto.conditions) * len(proto.scenarios) * proto.trials_per_block,
        sessions=sessions, balance=bal,
        imbalance="" if bal.balanced else design.imbalance(
            list(bal.conditions), bal.position_counts, bal.sessions_to_balance),
        outcomes=[o.value for o in TrialOutcome], metrics=_metrics(), alpha=options.alpha,
        family_size=k, smallest_p=smallest_p(n), smallest_p_holm=min(1.0, k * smallest_p(n)),
        can_reject=(k * smallest_p(n) if options.holm else smallest_p(n)) < options.alpha,
        power=power, power_note=note,
        power_figure=power_figure(power.result, options.target) if power else None,
        power_at_planned=at_planned, family=FAMILY,
        created=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    )


def build_prereg(database_or_session: Any, study_id: int, out_path: str | Path,
                 *, options: PowerOptions | None = None, seed: int = 0,
                 cohort: Cohort = "auto") -> Path:
    """Write the pre-registration of study ``study_id``: Markdown when ``out_path`` ends in
    ``.md``, else HTML. Returns the path."""
    opt = options or PowerOptions()
    with reading(database_or_session) as s:
        ctx = prereg_context(session=s, study_id=study_id, options=opt, seed=seed,
                             cohort=cohort)
    template = "prereg.md" if str(out_path).lower().endswith(".md") else "prereg.html"
    return render(template, out_path, c=ctx, options=opt)
