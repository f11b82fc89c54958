"""Shared builders of the report tests: a small real benchmark run and an HTML reader."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

from analysis.bench import BenchConfig, run_bench
from analysis.summary import write_summary

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "reports"
BENCH_PLANNERS = ("edge-mpc", "group-linear", "ped-linear")


def small_bench(out: Path) -> Path:
    """A real run: 3 planners x 2 generated trials per task of the synthetic scene, offline,
    perfect perception; writes ``trials.parquet`` and ``summary.csv`` into ``out``."""
    result = run_bench(BenchConfig(planners=BENCH_PLANNERS, scenes=("synthetic",),
                                   trials="generated", per_scenario=2, out=str(out)),
                       progress=False)
    write_summary(result.trials, out)
    return out


class Cells(HTMLParser):
    """Every ``<td>`` with a ``data-v`` attribute: its attributes, its text and its row's
    ``data-planner`` (as ``row-planner``)."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[dict[str, str]] = []
        self._open: dict[str, str] | None = None
        self._row: dict[str, str] = {}
        self.tables = 0
        self.images = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "tr":
            self._row = a
        if tag == "td" and "data-v" in a:
            self._open = {**a, "text": "", "row-planner": self._row.get("data-planner", "")}
        self.tables += tag == "table"
        self.images += tag == "img" and a.get("src", "").startswith("data:image/")

    def handle_data(self, data: str) -> None:
        if self._open is not None:
            self._open["text"] += data

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._open is not None:
            self.cells.append(self._open)
            self._open = None


def read_cells(html: str) -> Cells:
    parser = Cells()
    parser.feed(html)
    return parser


# --------------------------------------------------------------------------- a study database
#: hand-chosen ratings of the 6 real participants: (scenario, condition) -> item -> values
REAL_RATINGS: dict[tuple[str, str], dict[str, list[int]]] = {
    ("cross", "edge-mpc"): {"naturalness": [6, 7, 5, 6, 7, 6], "comfort": [5, 6, 6, 5, 7, 6]},
    ("cross", "crowdattn-rl"): {"naturalness": [3, 4, 4, 2, 5, 3],
                                "comfort": [5, 5, 6, 4, 6, 6]},
    ("flow", "edge-mpc"): {"naturalness": [5, 5, 6, 4, 6, 5], "comfort": [6, 6, 5, 6, 7, 5]},
    ("flow", "crowdattn-rl"): {"naturalness": [5, 4, 6, 5, 6, 5],
                               "comfort": [6, 6, 5, 6, 7, 5]},
}


def study_database(path: Path) -> tuple[object, int]:
    """A migrated SQLite study database built with the study app's own services: the paper's
    study, one session of 6 real participants and one of 6 simulated ones (codes ``SIM-``),
    every block rated (real: :data:`REAL_RATINGS`; simulated: all 4 for crowdattn-rl, 6 for
    edge-mpc), every trial completed, and two trials of the real session run as robot runs
    with telemetry (one reaching its goal, one colliding). Returns (database, study id)."""
    from studyapp.core.db import Database, make_engine
    from studyapp.models import TrialStatus, TrialUpdate
    from studyapp.models.robot import TelemetryBatchIn
    from studyapp.services import ratings, robot, sessions, telemetry
    from tests.factories import (
        ACTOR,
        make_participants,
        make_session,
        migrated_db,
        seed_study,
        sqlite_url,
    )
    from tests.studyapp.robot_helpers import add_robot, add_run, batch

    migrated_db(path)
    database = Database(make_engine(sqlite_url(path)))
    with database.write() as s:
        seeded = seed_study(s, prefix="T")
        sim = make_participants(s, study_id=seeded.study.id or 0, n=6, prefix="SIM")
        sim_session = make_session(s, study=seeded.study, people=[p for p, _ in sim])
        add_robot(s, seeded)
        for k, (run_id, event) in enumerate((("run-goal", "goal"), ("run-hit", "collision"))):
            add_run(s, seeded, run_id=run_id, trial_index=k)
            s.commit()
            for seq in range(3):
                body = batch(run_id, seq, events=[{"t_s": 1.4, "kind": event}]
                             if seq == 2 else None)
                res = telemetry.ingest_batch(session=s, token="robot-token-0123",
                                             batch=TelemetryBatchIn.model_validate(body))
                robot.settle_from_batch(session=s, result=res)
        for sess in (seeded.session, sim_session):
            detail = sessions.session_detail(session=s, session_id=sess.id or 0)
            for b in detail.blocks:
                for t in b.trials:
                    if t.status is TrialStatus.scheduled:
                        sessions.mark_trial(session=s, trial_id=t.id, actor=ACTOR,
                                            data=TrialUpdate(status=TrialStatus.completed,
                                                             outcome="reached_goal"))
        for tokens, blocks, simulated in (
            (seeded.tokens, seeded.blocks, False),
            ([t for _, t in sim], sessions.session_blocks(session=s,
                                                          session_id=sim_session.id or 0), True),
        ):
            for b in blocks:
                for i, token in enumerate(tokens):
                    if simulated:
                        v = 6 if b.condition == "edge-mpc" else 4
                        values = {"naturalness": v, "comfort": v}
                    else:
                        table = REAL_RATINGS[(b.scenario, b.condition)]
                        values = {item: vals[i] for item, vals in table.items()}
                    ratings.submit_block_ratings(session=s, token=token, block_id=b.id,
                                                 values=values,
                                                 client_submission_id=f"cid-{b.id}-{i}-x")
    return database, seeded.study.id or 0
