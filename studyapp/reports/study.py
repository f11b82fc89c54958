"""The field-study report (``crowdnav report study --db URL --study ID --out report.html``).

One HTML file from a study's database: the ratings figure (per scenario and item, the two
planners' boxes with every participant's points and lines pairing them), medians and IQR, the
Wilcoxon signed-rank table (exact p, matched-pairs rank-biserial, Holm over scenario x item),
order effects (first vs second planner of a scenario), trial outcomes, the metrics of the
trial logs (robot runs: duration, path length, minimum distance to people, step time), the
trajectory of every logged trial, the counterbalancing actually run, the codebook, and what
can and cannot be concluded with this many participants.

Simulated participants (the demo's) are recognised by :func:`is_simulated`, analysed apart
from real ones (never pooled), and labelled "simulated" wherever they appear.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sqlmodel import Session

from analysis.report.figures import colour, new_figure, to_data_uri
from analysis.report.render import render
from analysis.stats import median_iqr, wilcoxon_family
from studyapp.reports import reading

SIMULATED_CONSENT_PREFIX = "simulated"
SIMULATED_CODE_PREFIX = "SIM-"
FIELD_M = (10.0, 9.0)  # the paper's open space (REFERENCE.md section 5), x by y
ALPHA = 0.05


def is_simulated(code: str, consent_version: str) -> bool:
    """A participant is simulated when its consent version starts with ``simulated`` or its
    code with ``SIM-`` (the demo registers its participants so)."""
    return consent_version.lower().startswith(SIMULATED_CONSENT_PREFIX) or \
        code.upper().startswith(SIMULATED_CODE_PREFIX)


def compared_conditions(protocol: Any) -> tuple[str, str]:
    """The two planners a study is analysed on: ``(a, b)`` = the protocol's first and last
    condition (``protocol.conditions``; the paper's study: edge-mpc, crowdattn-rl).

    The one place this choice is made: the study report (Wilcoxon of ``a`` vs ``b``), the
    power report (pilot differences ``x_a - x_b``) and the pre-registration (its hypotheses)
    all take their pair from here.
    """
    conditions = list(protocol.conditions)
    return conditions[0], conditions[-1]


@dataclass
class Cohort:
    """The analysis of one kind of participant (real or simulated), never pooled."""

    label: str
    simulated: bool
    n_participants: int
    codes: list[str]
    figure: str | None
    medians: pd.DataFrame
    wilcoxon: pd.DataFrame
    order: pd.DataFrame
    conclusions: list[str]


# --------------------------------------------------------------------------- data
def _load(session: Session, study_id: int) -> dict[str, Any]:
    from studyapp.exports import codebook_dict, ratings_frame, trials_frame
    from studyapp.services import participants as participants_svc
    from studyapp.services import robot, telemetry
    from studyapp.services import sessions as sessions_svc
    from studyapp.services.studies import get_study

    study = get_study(session=session, study_id=study_id)
    people = participants_svc.list_participants(session=session, study_id=study_id)
    ratings = ratings_frame(session=session, study_id=study_id)
    trials = trials_frame(session=session, study_id=study_id)
    sim = {p.code: is_simulated(p.code, p.consent_version) for p in people}
    ratings["simulated"] = ratings["participant_code"].map(sim).fillna(False).astype(bool)
    runs, paths = [], {}
    for t in trials.itertuples():
        attempts = robot.trial_runs(session=session, trial_id=int(t.trial_id))
        if not attempts:
            continue
        run = attempts[-1]
        m = robot.run_metrics(session=session, run_pk=run.id or 0)
        runs.append({"trial_id": int(t.trial_id), "session_id": int(t.session_id),
                     "scenario": t.scenario, "condition": t.condition, "seq": int(t.seq),
                     "repetition": int(t.repetition), "attempts": len(attempts),
                     "run_state": run.state.value, "outcome": t.outcome,
                     "stand_in": run.planner_stand_in, **m.model_dump()})
        paths[int(t.trial_id)] = telemetry.samples_frame(session=session, run_pk=run.id or 0)
    blocks = []
    for s in sessions_svc.list_sessions(session=session, study_id=study_id):
        for b in sessions_svc.session_blocks(session=session, session_id=s.id or 0):
            blocks.append({"session_id": s.id, "cb_row": s.cb_row, "status": s.status.value,
                           "order": b.order, "scenario": b.scenario, "condition": b.condition,
                           "code": b.code})
    return {"study": study, "protocol": study.get_protocol(), "ratings": ratings,
            "trials": trials, "runs": pd.DataFrame(runs), "paths": paths,
            "blocks": pd.DataFrame(blocks), "codebook": codebook_dict(),
            "balance": sessions_svc.balance(session=session, study_id=study_id),
            "n_simulated": sum(sim.values()), "n_real": len(sim) - sum(sim.values()),
            "simjob": simulation_job(session, study_id)}


def simulation_job(session: Session, study_id: int) -> dict[str, Any] | None:
    """The study's latest finished matching simulation (:mod:`analysis.matching`): the job
    row and its summary, or None without one."""
    from analysis.matching import load_summary
    from studyapp.services.simjobs import latest_finished

    job = latest_finished(session=session, study_id=study_id)
    if job is None:
        return None
    return {"job": job, "summary": load_summary(job.out_dir)}


# --------------------------------------------------------------------------- statistics
def with_position(ratings: pd.DataFrame) -> pd.DataFrame:
    """``ratings`` plus ``position``: ``first`` / ``second`` planner of its scenario in its
    session (by block order)."""
    df = ratings.copy()
    rank = df.groupby(["session_id", "scenario"])["block_order"].rank(method="dense")
    df["position"] = np.where(rank == 1, "first", "second")
    return df


def smallest_p(n_pairs: int) -> float:
    """The smallest two-sided exact Wilcoxon p-value with ``n_pairs`` non-zero differences."""
    return min(1.0, 2.0 / 2.0**n_pairs) if n_pairs > 0 else 1.0


def _conclusions(wil: pd.DataFrame, n: int, a: str, b: str) -> list[str]:
    k = int(wil["p"].notna().sum())  # tests without a non-zero difference are not in Holm
    lines = [f"{n} participants, so at most {n} pairs per test: the smallest possible "
             f"two-sided exact p is 2/2^{n} = {smallest_p(n):.3f}, and after Holm over the "
             f"{k} tests the smallest possible adjusted p is {min(1.0, k * smallest_p(n)):.3f}."]
    if k * smallest_p(n) >= ALPHA:
        lines.append(f"So no difference can be significant at {ALPHA} here whatever the "
                     "ratings: the tests cannot show a difference, and a non-significant "
                     "result is not evidence that the planners are rated alike.")
    sig = wil[wil["reject"]]
    for r in sig.itertuples():
        lines.append(f"{r.scenario} / {r.item}: {a} vs {b} differ (Holm p = {r.p_holm:.3f}, "
                     f"r_rb = {r.r_rb:+.2f}).")
    untestable = wil[wil["p"].isna()]
    if len(untestable):
        names = ", ".join(f"{r.scenario} / {r.item}" for r in untestable.itertuples())
        lines.append(f"No test for {names}: every participant rated both planners alike.")
    if sig.empty and k:
        lines.append("No scenario x item differs after Holm correction. What the data can "
                     "show: the direction and size of each difference (medians, r_rb) as "
                     "estimates for planning a larger study; what it cannot show: that one "
                     "planner is rated better, or that the two are equivalent.")
    return lines


def _cohort(data: dict[str, Any], simulated: bool) -> Cohort | None:
    ratings = data["ratings"]
    part = ratings[ratings["simulated"] == simulated]
    if part.empty:
        return None
    proto = data["protocol"]
    a, b = compared_conditions(proto)
    df = with_position(part.assign(value=part["value"].astype(float)))
    kw: dict[str, Any] = dict(dv="value", subject="participant_code")
    wil = wilcoxon_family(df, within="condition", a=a, b=b, by=["scenario", "item"], **kw)
    order = wilcoxon_family(df, within="position", a="first", b="second",
                            by=["scenario", "item"], **kw)
    medians = median_iqr(df, dv="value", by=["scenario", "item", "condition"])
    codes = sorted(set(df["participant_code"]))
    label = "simulated participants" if simulated else "real participants"
    return Cohort(label=label, simulated=simulated, n_participants=len(codes), codes=codes,
                  figure=ratings_figure(df, proto.conditions, proto.item_keys, label),
                  medians=medians, wilcoxon=wil, order=order,
                  conclusions=_conclusions(wil, len(codes), a, b))


# --------------------------------------------------------------------------- figures
def ratings_figure(df: pd.DataFrame, conditions: list[str], items: list[str],
                   label: str) -> str:
    """Per scenario (columns) and item (rows): a box per planner, each participant's two
    ratings as points joined by a line. SVG data URI."""
    scenarios = list(dict.fromkeys(df["scenario"]))
    fig, axes = new_figure(2.9 * len(scenarios) + 0.6, 2.6 * len(items), ncols=len(scenarios),
                           nrows=len(items), squeeze=False, sharey=True)
    rng = np.random.default_rng(0)  # only the horizontal jitter of the points
    for i, item in enumerate(items):
        for j, scenario in enumerate(scenarios):
            ax = axes[i][j]
            g = df[(df["item"] == item) & (df["scenario"] == scenario)]
            data = [g.loc[g["condition"] == c, "value"].to_numpy(float) for c in conditions]
            ax.boxplot(data, positions=range(len(conditions)), widths=0.45,
                       medianprops={"color": "k", "lw": 2}, showfliers=False,
                       boxprops={"color": "0.45"}, whiskerprops={"color": "0.45"},
                       capprops={"color": "0.45"})
            wide = g.pivot_table(index="participant_code", columns="condition", values="value")
            jit = {code: rng.uniform(-0.08, 0.08) for code in wide.index}
            for code, row in wide.iterrows():
                xs = [k + jit[code] for k, c in enumerate(conditions) if c in row and
                      np.isfinite(row[c])]
                ys = [row[c] for c in conditions if c in row and np.isfinite(row[c])]
                ax.plot(xs, ys, color="0.6", lw=0.8, zorder=2)
                ax.scatter(xs, ys, s=22, zorder=3,
                           color=[colour(k) for k, c in enumerate(conditions) if c in row
                                  and np.isfinite(row[c])])
            ax.set_xticks(range(len(conditions)), conditions)
            ax.set_ylim(0.5, 7.5)
            ax.set_yticks(range(1, 8))
            ax.grid(axis="y", color="0.92")
            ax.set_title(f"{scenario}: {item}")
            if j == 0:
                ax.set_ylabel("rating (1-7)")
    fig.suptitle(f"Ratings, {label}: one line per participant", fontsize=10)
    fig.tight_layout()
    return to_data_uri(fig, "svg")


def trajectories_figure(runs: pd.DataFrame, paths: dict[int, pd.DataFrame],
                        conditions: list[str]) -> str | None:
    """Small multiples, one panel per logged trial (session order): the robot's path in its
    planner's colour, the people's tracks in grey, the group spaces at mid-run. PNG URI."""
    if runs.empty:
        return None
    runs = runs.sort_values(["session_id", "seq"])
    n = len(runs)
    ncols = min(6, n)
    nrows = int(np.ceil(n / ncols))
    fig, axes = new_figure(2.2 * ncols, 2.1 * nrows + 0.3, ncols=ncols, nrows=nrows,
                           squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, r in zip(axes.ravel(), runs.itertuples(), strict=False):
        df = paths[int(r.trial_id)]
        if not df.empty:
            tracks: dict[int, list[tuple[float, float]]] = {}
            for people in df["people"]:
                for pid, x, y, *_v in people:
                    tracks.setdefault(int(pid), []).append((x, y))
            for pts in tracks.values():
                arr = np.asarray(pts)
                ax.plot(arr[:, 0], arr[:, 1], color="0.78", lw=0.6)
            mid = df.iloc[len(df) // 2]
            for poly in mid["groups"]:
                p = np.asarray(poly, float)
                if len(p) >= 3:
                    ax.fill(p[:, 0], p[:, 1], color="#7570b3", alpha=0.18)
            c = colour(conditions.index(r.condition)) if r.condition in conditions else "k"
            ax.plot(df["x_m"], df["y_m"], color=c, lw=1.8)
            ax.scatter(df["x_m"].iloc[-1], df["y_m"].iloc[-1], s=16, color=c)
        ax.set_xlim(0, FIELD_M[0])
        ax.set_ylim(0, FIELD_M[1])
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.set_title(f"#{r.trial_id} {r.scenario} {r.condition}\n{r.outcome or r.run_state}",
                     fontsize=7)
    fig.suptitle("Every logged trial: robot path (planner colour), people (grey), group "
                 "spaces at mid-run (purple); field 10 m x 9 m", fontsize=9)
    fig.tight_layout()
    return to_data_uri(fig, "png")


# --------------------------------------------------------------------------- the report
def build_study_report(database_or_session: Any, study_id: int, out_path: str | Path) -> Path:
    """Write the report of study ``study_id`` to ``out_path``; returns the path.

    ``database_or_session``: a :class:`studyapp.core.db.Database` (read in one read session)
    or an open SQLModel ``Session``.
    """
    with reading(database_or_session) as s:
        data = _load(s, study_id)
    proto = data["protocol"]
    a, b = compared_conditions(proto)
    cohorts = [c for c in (_cohort(data, False), _cohort(data, True)) if c]
    trials: pd.DataFrame = data["trials"]
    outcomes = (trials.assign(outcome=trials["outcome"].fillna("(none)"))
                .groupby(["scenario", "condition", "outcome"], sort=False).size()
                .rename("n").reset_index())
    runs: pd.DataFrame = data["runs"]
    run_summary = pd.DataFrame()
    if not runs.empty:
        cols = ["duration_s", "driving_s", "paused_s", "path_length_m",
                "min_dist_true_people_m", "min_dist_tracked_people_m", "step_ms_mean"]
        run_summary = (runs.assign(**{c: runs[c].astype(float) for c in cols})
                       .groupby(["scenario", "condition"], sort=False)[cols].median()
                       .reset_index())
        run_summary.insert(2, "n", runs.groupby(["scenario", "condition"], sort=False)
                           .size().to_numpy())
    study = data["study"]
    simjob = data["simjob"]
    if simjob is not None:
        from analysis.matching import PARTS, field_vs_simulation

        summary = simjob["summary"]
        simjob = {**simjob, "comparison": field_vs_simulation(trials, run_summary, summary),
                  "bench": summary[summary["part"] == PARTS[1]]}
    return render(
        "study.html", out_path, study=study, protocol=proto, cohorts=cohorts,
        n_real=data["n_real"], n_simulated=data["n_simulated"], outcomes=outcomes,
        runs=runs, run_summary=run_summary, blocks=data["blocks"], balance=data["balance"],
        trajectories=trajectories_figure(runs, data["paths"], proto.conditions),
        codebook=data["codebook"], alpha=ALPHA, a=a, b=b, n_ratings=len(data["ratings"]),
        created=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"), simjob=simjob,
    )
