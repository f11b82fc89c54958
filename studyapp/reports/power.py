"""The power report of a study (``crowdnav report power --db URL --study ID --out power.html``).

The pilot is the study's own ratings: per participant and scenario x item, the difference
``x_a - x_b`` of the two planners the study report compares (``a``, ``b`` from
:func:`studyapp.reports.study.compared_conditions`), paired as
:func:`analysis.stats.paired.paired_values` pairs them.
Real participants are the pilot when there are any; otherwise the simulated ones, and the
report says so (never both pooled). :func:`analysis.stats.power.plan_sample_size` does the
rest; the page shows the power curve with its Monte-Carlo band and the target line, the N
needed per test with its bootstrap interval, and what the run cost.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from sqlmodel import Session

from analysis.errors import AnalysisError
from analysis.report.figures import colour, new_figure, to_data_uri
from analysis.report.render import render
from analysis.stats.paired import paired_values
from analysis.stats.power import (
    FAMILY,
    PilotDifferences,
    PowerOptions,
    PowerResult,
    plan_sample_size,
)
from studyapp.reports import reading
from studyapp.reports.study import compared_conditions, is_simulated, smallest_p

Cohort = Literal["auto", "real", "simulated"]


def family_label(scenario: str, item: str) -> str:
    """The name of one test of the family: ``"cross / naturalness"``."""
    return f"{scenario} / {item}"


def study_pilot(*, session: Session, study_id: int,
                cohort: Cohort = "auto") -> tuple[PilotDifferences, str]:
    """The study's paired rating differences as a pilot (tests in protocol order: scenario,
    then item) and the cohort used. ``cohort``: ``real``, ``simulated`` or ``auto`` (real
    when any real participant rated, else simulated).

    Raises
    ------
    NotFound : no such study. AnalysisError : no ratings of that cohort.
    """
    from studyapp.exports import ratings_frame
    from studyapp.services import participants as participants_svc
    from studyapp.services.studies import get_study

    study = get_study(session=session, study_id=study_id)
    proto = study.get_protocol()
    people = participants_svc.list_participants(session=session, study_id=study_id)
    sim = {p.code: is_simulated(p.code, p.consent_version) for p in people}
    ratings = ratings_frame(session=session, study_id=study_id)
    ratings["simulated"] = ratings["participant_code"].map(sim).fillna(False).astype(bool)
    if cohort == "auto":
        cohort = "real" if (~ratings["simulated"]).any() else "simulated"
    part = ratings[ratings["simulated"] == (cohort == "simulated")]
    if part.empty:
        raise AnalysisError(f"study {study_id} has no ratings of {cohort} participants: "
                            "a power estimate needs pilot ratings")
    a, b = compared_conditions(proto)
    codes = sorted(set(part["participant_code"]))
    tests, cols = [], []
    for scenario in proto.scenarios:
        for item in proto.item_keys:
            g = part[(part["scenario"] == scenario) & (part["item"] == item)]
            pairs = paired_values(g, dv="value", within="condition",
                                  subject="participant_code", a=a, b=b)
            tests.append(family_label(scenario, item))
            cols.append(pairs.set_index("participant_code")["diff"].reindex(codes)
                        .to_numpy(float))
    values = np.column_stack(cols)
    if not np.isfinite(values).any():
        raise AnalysisError(f"study {study_id}: no participant rated both {a} and {b} "
                            "in any scenario: no paired differences for a power estimate")
    source = (f"study {study_id} ({study.name}), {len(codes)} {cohort} participants, "
              f"{a} - {b}")
    return PilotDifferences(values, tuple(tests), tuple(codes), source), cohort


def power_figure(result: PowerResult, target: float) -> str:
    """Power against N per test (lines, Wilson band shaded) and the family (dashed), the
    target as a horizontal line. SVG data URI."""
    fig, ax = new_figure(7.2, 3.8)
    curve = result.curve
    for i, name in enumerate([*result.tests, FAMILY]):
        part = curve[curve["test"] == name]
        c = "k" if name == FAMILY else colour(i)
        ax.fill_between(part["n"], part["ci_low"], part["ci_high"], color=c, alpha=0.15, lw=0)
        ax.plot(part["n"], part["power"], color=c, lw=1.6, ls="--" if name == FAMILY else "-",
                marker="o", ms=2.5, label=name)
    ax.axhline(target, color="#a3261b", lw=1, ls=":")
    ax.text(curve["n"].min(), target + 0.015, f"{target:.0%} power", color="#a3261b", fontsize=8)
    ax.set_xlabel("participants N")
    ax.set_ylabel("power")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(color="0.92")
    ax.legend(loc="lower right", fontsize=7, ncol=2)
    fig.tight_layout()
    return to_data_uri(fig, "svg")


@dataclass
class PowerPlan:
    """What the power report and the pre-registration show: the pilot and its estimate."""

    pilot: PilotDifferences
    result: PowerResult
    simulated: bool
    seed: int
    smallest_p_pilot: float

    def n_text(self, value: Any) -> str:
        """An N of the table: an integer, ``> n_max`` when not reached (inf), ``not run``
        when not estimated (NaN: no bootstrap)."""
        if value is None or (isinstance(value, float) and math.isinf(value)):
            return f"> {self.result.options.n_max}"
        if isinstance(value, float) and math.isnan(value):
            return "not run"
        return str(int(value))


def plan_for_study(*, session: Session, study_id: int, options: PowerOptions, seed: int = 0,
                   cohort: Cohort = "auto") -> PowerPlan:
    """The pilot of study ``study_id`` and its sample-size estimate (``seed`` seeds one
    ``numpy.random.default_rng`` that drives every draw)."""
    pilot, used = study_pilot(session=session, study_id=study_id, cohort=cohort)
    result = plan_sample_size(pilot, options, np.random.default_rng(seed))
    return PowerPlan(pilot=pilot, result=result, simulated=used == "simulated", seed=seed,
                     smallest_p_pilot=smallest_p(len(pilot.participants)))


def build_power_report(database_or_session: Any, study_id: int, out_path: str | Path,
                       *, options: PowerOptions | None = None, seed: int = 0,
                       cohort: Cohort = "auto") -> tuple[Path, PowerPlan]:
    """Write the power report of study ``study_id`` to ``out_path``; returns the path and the
    plan. ``database_or_session``: a :class:`studyapp.core.db.Database` or a ``Session``."""
    opt = options or PowerOptions()
    with reading(database_or_session) as s:
        plan = plan_for_study(session=s, study_id=study_id, options=opt, seed=seed,
                              cohort=cohort)
    path = render("power.html", out_path, plan=plan, result=plan.result, options=opt,
                  pilot=plan.pilot, pilot_table=plan.pilot.frame(), study_id=study_id,
                  figure=power_figure(plan.result, opt.target), family=FAMILY,
                  created=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"))
    return path, plan
