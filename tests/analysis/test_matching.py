"""The matching simulation (:mod:`analysis.matching`): its units, its summary against
hand-computed cases, the field-vs-simulation table, and the study report's section built from
a real job (run by the worker's own code) whose numbers equal the job's summary."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest
from sqlmodel import select

from analysis.matching import (
    PARTS,
    FieldRun,
    MatchingConfig,
    MatchingError,
    field_units,
    field_vs_simulation,
    load_summary,
    summary_frame,
)
from analysis.matching.collection import write_matching_summary
from analysis.matching.config import SUMMARY_FILE
from tests.analysis.report_fixtures import Cells


class RowCells(Cells):
    """:class:`Cells` that also note their row's ``data-scenario`` (as ``row-scenario``)."""

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        super().handle_starttag(tag, attrs)
        if tag == "td" and self._open is not None:
            self._open["row-scenario"] = self._row.get("data-scenario", "")


def read_cells(html: str) -> RowCells:
    parser = RowCells()
    parser.feed(html)
    return parser


def _config(tmp_path: Path, **kw: object) -> MatchingConfig:
    base: dict[str, object] = dict(planners=("straight", "ped-linear"),
                                   scenarios=("cross", "flow"), out=str(tmp_path), seeds=2)
    return MatchingConfig(**(base | kw))  # type: ignore[arg-type]


def test_units_run_the_assignments_the_study_schedule_uses(tmp_path: Path) -> None:
    """The app's design service lists every starting-position assignment the planned
    sessions' trials use; the field part runs exactly those (not only the 3 rotations)."""
    from studyapp.models import paper_protocol
    from studyapp.services import design, sessions

    proto = paper_protocol(seed=7)
    used: dict[str, set[tuple[int, ...]]] = {"cross": set(), "flow": set()}
    for row in range(proto.sessions_planned):  # the schedule itself, trial by trial
        for block in sessions.build_schedule(proto, row).blocks:
            used[block.scenario].update(t.positions for t in block.trials)
    rotations = {(0, 1, 2), (1, 2, 0), (2, 0, 1)}
    assert any(used[s] - rotations for s in used), "this seed's schedule uses a non-rotation"
    config = _config(tmp_path, assignments=design.planned_assignments(proto), seeds=1)
    units = field_units(config)
    for scenario in ("cross", "flow"):
        got = {u.positions for u in units if u.scenario == scenario and u.planner == "straight"}
        assert got == used[scenario]
    assert len(units) == 2 * sum(len(v) for v in used.values())


def test_assignments_must_be_permutations_of_the_positions(tmp_path: Path) -> None:
    with pytest.raises(MatchingError, match=r"assignments: \[0, 0, 1\] of scenario cross"):
        _config(tmp_path, assignments={"cross": ((0, 0, 1),), "flow": ((0, 1, 2),)})
    with pytest.raises(MatchingError, match="none given for scenario flow"):
        _config(tmp_path, assignments={"Cross": ((0, 1, 2),)})


def test_units_rotate_every_group_over_every_position(tmp_path: Path) -> None:
    units = field_units(_config(tmp_path))
    assert len(units) == 2 * 2 * 3 * 2
    for planner in ("straight", "ped-linear"):
        for scenario in ("cross", "flow"):
            mine = [u for u in units if u.planner == planner and u.scenario == scenario]
            for g in range(3):  # group g stands at each position once per seed
                assert sorted(u.positions[g] for u in mine if u.seed_index == 0) == [0, 1, 2]
    # every planner sees the same people: the same seeds on the same rotation
    seeds = {(u.scenario, u.rotation, u.seed_index): set() for u in units}
    for u in units:
        seeds[(u.scenario, u.rotation, u.seed_index)].add(u.seed)
    assert all(len(v) == 1 for v in seeds.values())
    assert len({u.key for u in units}) == len(units)


@pytest.mark.parametrize(("kw", "field"), [
    ({"planners": ()}, "planners"), ({"planners": ("nope",)}, "planners"),
    ({"scenarios": ("corridor",)}, "scenarios"), ({"seeds": 0}, "seeds"),
    ({"bench_per_scenario": 51}, "bench_per_scenario")])
def test_bad_configs_name_the_field(tmp_path: Path, kw: dict[str, object], field: str) -> None:
    with pytest.raises(MatchingError, match=f"^{field}:"):
        _config(tmp_path, **kw)


def _field_run(planner: str, scenario: str, outcome: str, mind: float, pl: float,
               dur: float, step: float) -> dict[str, object]:
    return FieldRun(job_key=f"{planner}{scenario}{mind}", planner=planner, runs_as=planner,
                    scenario=scenario, rotation=0, positions="0,1,2", seed_index=0, seed=1,
                    outcome=outcome, success=outcome == "goal",
                    collision=outcome == "collision", timeout=outcome == "timeout", error="",
                    n_samples=10, duration_s=dur, path_length_m=pl, min_dist_true_people_m=mind,
                    min_dist_tracked_people_m=mind - 0.1,
                    step_ms_mean=step, step_ms_p95=step, time_limit_s=60.0).as_row()


def test_summary_by_hand() -> None:
    field = pd.DataFrame([
        _field_run("a", "cross", "goal", 0.6, 8.0, 10.0, 2.0),
        _field_run("a", "cross", "collision", 0.2, 4.0, 5.0, 4.0),
        _field_run("a", "cross", "timeout", 1.0, 6.0, 60.0, 3.0),
        _field_run("a", "flow", "goal", float("nan"), 8.0, 10.0, 1.0),
    ])
    bench = pd.DataFrame({
        "planner": ["a", "a"], "task": ["flow", "flow"], "success": [True, False],
        "collision": [False, True], "timeout": [False, False],
        "min_ped_dist_all_m": [0.5, 0.1], "path_length_m": [10.0, 3.0],
        "nav_time_s": [8.0, 2.0], "planner_time_mean_s": [0.002, 0.004]})
    s = summary_frame(field, bench, {"a": "study-a"}).set_index(["part", "scenario"])
    cross = s.loc[(PARTS[0], "cross")]
    assert cross["n"] == 3 and cross["SR"] == pytest.approx(1 / 3)
    assert cross["collisions"] == 1 and cross["timeouts"] == 1
    assert cross["MinD_m"] == pytest.approx(0.6) and cross["PL_m"] == pytest.approx(6.0)
    assert cross["duration_s"] == pytest.approx(25.0) and cross["step_ms"] == pytest.approx(3.0)
    flow = s.loc[(PARTS[0], "flow")]
    assert flow["SR"] == 1.0 and math.isnan(flow["MinD_m"])  # nobody tracked
    b = s.loc[(PARTS[1], "flow")]
    assert (b["planner"], b["runs_as"]) == ("study-a", "a")  # the study's name, what ran
    assert b["n"] == 2 and b["SR"] == 0.5 and b["collisions"] == 1
    assert b["MinD_m"] == pytest.approx(0.3) and b["PL_m"] == pytest.approx(6.5)
    assert b["duration_s"] == pytest.approx(5.0) and b["step_ms"] == pytest.approx(3.0)


def test_summary_file_is_written_whole_or_not_at_all(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The app reads ``summary.csv`` while the worker runs: a write that fails half-way (here
    to_csv raising after some bytes) leaves the previous summary as it was, no partial file."""
    field = pd.DataFrame([_field_run("a", "cross", "goal", 0.6, 8.0, 10.0, 2.0)])
    bench = pd.DataFrame({
        "planner": ["a"], "task": ["flow"], "success": [True], "collision": [False],
        "timeout": [False], "min_ped_dist_all_m": [0.5], "path_length_m": [10.0],
        "nav_time_s": [8.0], "planner_time_mean_s": [0.002]})
    first = write_matching_summary(field, bench, tmp_path)
    before = (tmp_path / SUMMARY_FILE).read_bytes()
    real_to_csv = pd.DataFrame.to_csv

    def half_then_fail(self: pd.DataFrame, path: object, **kw: object) -> None:
        real_to_csv(self.head(0), path, **kw)  # the header only, then the disk fills up
        raise OSError("no space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_csv", half_then_fail)
    with pytest.raises(OSError):
        write_matching_summary(field, bench, tmp_path)
    monkeypatch.undo()
    assert (tmp_path / SUMMARY_FILE).read_bytes() == before
    assert len(load_summary(tmp_path)) == len(first) == 2


def test_field_vs_simulation_by_hand() -> None:
    trials = pd.DataFrame({"scenario": ["cross"] * 4, "condition": ["a", "a", "a", "b"],
                           "outcome": ["reached_goal", "collision", None, "reached_goal"]})
    runs = pd.DataFrame({"scenario": ["cross"], "condition": ["a"], "n": [2],
                         "duration_s": [12.0], "path_length_m": [8.5],
                         "min_dist_true_people_m": [0.7],
                         "min_dist_tracked_people_m": [0.55]})
    summary = summary_frame(pd.DataFrame([_field_run("a", "cross", "goal", 0.6, 8.0, 10.0,
                                                     2.0)]), pd.DataFrame())
    t = field_vs_simulation(trials, runs, summary).set_index(["planner", "scenario"])
    a = t.loc[("a", "cross")]
    assert (a["field_trials"], a["field_reached"], a["field_collisions"]) == (2, 1, 1)
    assert (a["field_runs"], a["field_PL_m"], a["field_MinD_m"]) == (2, 8.5, 0.7)
    assert a["field_MinD_tracked_m"] == 0.55
    assert (a["sim_n"], a["sim_SR"], a["sim_MinD_m"]) == (1, 1.0, 0.6)
    b = t.loc[("b", "cross")]
    assert b["field_trials"] == 1 and math.isnan(b["sim_n"])  # no simulation of b


def test_report_section_equals_the_job_summary(tmp_path: Path) -> None:
    """A study (straight vs ped-linear: fast) with one session whose trials all ended,
    two of them in collisions; a real job of 12 field + 4 benchmark runs."""
    from studyapp import matching_worker
    from studyapp.core.db import Database, make_engine
    from studyapp.exports import trials_frame
    from studyapp.models import Trial, TrialOutcome, TrialStatus, paper_protocol, utcnow
    from studyapp.models.simjobs import SimJob, SimJobStatus
    from studyapp.reports.study import build_study_report
    from studyapp.services import sessions
    from tests.factories import end_all_trials, migrated_db, seed_study, sqlite_url

    database = Database(make_engine(sqlite_url(migrated_db(tmp_path / "study.db"))))
    protocol = paper_protocol(seed=2).model_copy(update={"conditions": ["straight",
                                                                        "ped-linear"]})
    with database.write() as s:
        seeded = seed_study(s, protocol=protocol)
        study_id, sid = seeded.study.id or 0, seeded.session.id or 0
        first = [b for b in seeded.blocks if b.condition == "straight"][0]
        for t in s.exec(select(Trial).where(Trial.block_id == first.id)).all()[:2]:
            sessions.record_trial_outcome(session=s, trial_id=t.id or 0,
                                          status=TrialStatus.completed,
                                          outcome=TrialOutcome.collision, notes="", reason="",
                                          actor="test")
        end_all_trials(s, sid)
        job = SimJob(study_id=study_id, study_key=seeded.study.key, seeds=1, bench_trials=1,
                     bench_source="synthetic", created_at=utcnow())
        s.add(job)
        s.flush()
        job.out_dir = str(tmp_path / f"job-{job.id}")
        s.commit()
        job_id = job.id or 0
    # the worker's own body, in this process (the app starts it as a child process)
    assert matching_worker.run_worker(database=database, job_id=job_id) == 0
    with database.read() as s:
        done = s.get(SimJob, job_id)
        assert done is not None and done.status is SimJobStatus.done, done
        out_dir = done.out_dir
    summary = load_summary(out_dir)
    assert set(summary["part"]) == set(PARTS)
    html = build_study_report(database, study_id, tmp_path / "report.html").read_text()

    def table(table_id: str) -> list[dict[str, str]]:
        start = html.index(f'id="{table_id}"')
        return read_cells(html[start:html.index("</table>", start)]).cells

    assert 'id="simulation"' in html and 'id="simulation-synthetic"' in html
    assert "not with people" in html  # labelled as simulation
    with database.read() as s:
        trials = trials_frame(session=s, study_id=study_id)
    outcome_of = {"field_trials": None, "field_reached": "reached_goal",
                  "field_collisions": "collision"}
    sim = summary[summary["part"] == PARTS[0]].set_index(["planner", "scenario"])
    seen = {"field": 0, "sim": 0}
    for c in table("simulation-comparison"):
        stat, planner, scenario = c.get("data-stat", ""), c["row-planner"], c["row-scenario"]
        if stat in outcome_of:  # the field trials, counted from the database by hand
            mine = trials[(trials["condition"] == planner) & (trials["scenario"] == scenario)]
            want = mine["outcome"].notna() if outcome_of[stat] is None else (
                mine["outcome"] == outcome_of[stat])
            assert float(c["data-v"]) == int(want.sum()), (stat, planner, scenario)
            seen["field"] += 1
        elif stat.startswith("sim_"):
            col = {"sim_n": "n", "sim_duration_s": "duration_s",
                   "sim_step_ms": "step_ms"}.get(stat, stat.removeprefix("sim_"))
            assert float(c["data-v"]) == pytest.approx(
                float(sim.loc[(planner, scenario), col]), rel=1e-12), (stat, planner, scenario)
            seen["sim"] += 1
    assert seen == {"field": 3 * len(sim), "sim": 7 * len(sim)} and len(sim) == 4
    hits = trials[trials["outcome"] == "collision"]
    assert len(hits) == 2 and set(hits["condition"]) == {"straight"}
    bench = summary[summary["part"] == PARTS[1]].set_index(["planner", "scenario"])
    cells = table("simulation-bench")
    assert len(cells) == len(bench) * 7
    for c in cells:
        want = bench.loc[(c["row-planner"], c["row-scenario"]), c["data-stat"]]
        assert float(c["data-v"]) == pytest.approx(float(want), rel=1e-12)
