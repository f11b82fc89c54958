"""Factories for study-app tests: settings on a temp SQLite file, studies, people, sessions,
and the console helpers of the HTML tests (:class:`Console`, :func:`login`, ...).

Every factory goes through the real services (so audit rows and invariants are real).
Mutating factories take a SQLModel session from ``Database.write()``.
"""

from __future__ import annotations

import datetime as dt
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from httpx2 import Response  # what TestClient returns (pyproject: httpx2 for starlette)
from sqlmodel import Session

from studyapp.core import migrate
from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.models import (
    Block,
    Experimenter,
    ExperimenterCreate,
    Participant,
    ParticipantCreate,
    Role,
    SessionCreate,
    Study,
    StudyCreate,
    StudyProtocol,
    StudySession,
    TrialOutcome,
    TrialStatus,
    paper_protocol,
)
from studyapp.services import experimenters, participants, sessions, studies

ACTOR = "experimenter:factory"
PASSWORD = "correct-horse-battery"
SECRET = "test-secret-key-0123456789abcdef"


def sqlite_url(path: Path) -> str:
    return f"sqlite:///{path}"


def make_settings(db_path: Path, **overrides: object) -> Settings:
    """Settings on ``db_path`` with a fixed secret (no environment needed)."""
    # data_folder: a test's files stay in its own folder on PostgreSQL too
    values: dict[str, object] = {"db_url": sqlite_url(db_path), "secret_key": SECRET,
                                 "data_folder": db_path.parent}
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


def migrated_db(path: Path, template: Path | None = None) -> Path:
    """A database file at ``path`` at the head revision (copied from ``template`` if given)."""
    if template is not None:
        shutil.copyfile(template, path)
    else:
        migrate.upgrade(sqlite_url(path))
    return path


def make_study(
    session: Session, *, protocol: StudyProtocol | None = None, name: str = "Field study"
) -> Study:
    return studies.create_study(
        session=session, data=StudyCreate(name=name, protocol=protocol or paper_protocol(seed=7)),
        actor=ACTOR,
    )


def make_experimenter(
    session: Session, *, username: str = "alice", password: str = PASSWORD,
    role: Role = Role.admin,
) -> Experimenter:
    return experimenters.create_experimenter(
        session=session, data=ExperimenterCreate(username=username, password=password, role=role),
        actor=ACTOR,
    )


def make_participants(
    session: Session, *, study_id: int, n: int, prefix: str = "T"
) -> list[tuple[Participant, str]]:
    """``n`` consenting participants with codes ``{prefix}-001``...; returns (row, token)."""
    out = []
    for i in range(n):
        out.append(participants.register_participant(
            session=session,
            data=ParticipantCreate(study_id=study_id, consent_version="v1", consent_given=True,
                                   code=f"{prefix}-{i + 1:03d}", age_band="25-34",
                                   robot_familiarity=3),
            actor=ACTOR,
        ))
    return out


def make_session(
    session: Session, *, study: Study, people: list[Participant],
    session_date: dt.date = dt.date(2026, 5, 4),
) -> StudySession:
    """A session with ``people`` split into the protocol's groups in order."""
    proto = study.get_protocol()
    ids = [p.id or 0 for p in people]
    groups = [ids[g * proto.group_size:(g + 1) * proto.group_size]
              for g in range(proto.n_groups)]
    return sessions.start_session(
        session=session, data=SessionCreate(study_id=study.id or 0, session_date=session_date,
                                  groups=groups), actor=ACTOR)


@dataclass
class Seeded:
    """A paper study with one session of 6 participants (and their rating tokens)."""

    study: Study
    session: StudySession
    participants: list[Participant]
    tokens: list[str]
    blocks: list[Block] = field(default_factory=list)

    @property
    def items(self) -> list[str]:
        return self.study.get_protocol().item_keys


def end_all_trials(session: Session, session_id: int,
                   outcome: TrialOutcome = TrialOutcome.reached_goal) -> None:
    """Mark every unmarked trial of the session completed with ``outcome`` (blocks can then
    be rated: ratings wait until a block's trials have ended)."""
    for b in sessions.session_detail(session=session, session_id=session_id).blocks:
        for t in b.trials:
            if t.status not in ("completed", "aborted"):
                sessions.record_trial_outcome(session=session, trial_id=t.id,
                                              status=TrialStatus.completed, outcome=outcome,
                                              notes="", reason="", actor=ACTOR)


def seed_study(session: Session, *, prefix: str = "T", protocol: StudyProtocol | None = None,
               ) -> Seeded:
    study = make_study(session, protocol=protocol)
    n = study.get_protocol().n_participants
    people = make_participants(session, study_id=study.id or 0, n=n, prefix=prefix)
    study_session = make_session(session, study=study, people=[p for p, _ in people])
    blocks = sessions.session_blocks(session=session, session_id=study_session.id or 0)
    return Seeded(study=study, session=study_session, participants=[p for p, _ in people],
                  tokens=[t for _, t in people], blocks=blocks)


# --------------------------------------------------------------------------- console (HTML)
CSRF_RE = re.compile(r'name="csrf_token" value="([^"]+)"')

#: the console's study form filled in with the paper's design
PAPER_FORM = {
    "name": "Field study",
    "description": "",
    "scenarios": "cross, flow",
    "conditions": "edge-mpc, crowdattn-rl",
    "trials_per_block": "3",
    "n_groups": "3",
    "group_size": "2",
    "counterbalancing": "paper",
    "flip": "within_session",
    "sessions_planned": "1",
    "seed": "7",
}


def add_console_accounts(database: Database) -> None:
    """Accounts ``exp`` (experimenter) and ``obs`` (observer), password :data:`PASSWORD`."""
    with database.write() as session:
        make_experimenter(session, username="exp", role=Role.experimenter)
        make_experimenter(session, username="obs", role=Role.observer)


def csrf_of(html: str) -> str:
    m = CSRF_RE.search(html)
    assert m, "page has no csrf_token field"
    return m.group(1)


@dataclass
class Console:
    """A logged-in test client with the session's CSRF token."""

    client: TestClient
    csrf: str

    def post(self, url: str, data: dict[str, str] | None = None, **kw: Any) -> Response:
        return self.client.post(url, data={"csrf_token": self.csrf, **(data or {})},
                                follow_redirects=False, **kw)

    def get(self, url: str, **kw: Any) -> Response:
        return self.client.get(url, **kw)

    # ---- the paper's study, step by step
    def create_paper_study(self, name: str = "Field study") -> str:
        r = self.post("/console/studies", PAPER_FORM | {"name": name})
        assert r.status_code == 303, r.text
        return r.headers["location"]

    def register(self, study_url: str) -> tuple[str, str]:
        """Register one participant; returns (participant page URL, rating link path)."""
        r = self.post(f"{study_url}/participants", {"consent_version": "v1",
                                                   "consent_given": "yes"})
        assert r.status_code == 303, r.text  # POST-redirect-GET
        page_url = r.headers["location"]
        r = self.get(page_url)
        link = re.search(r'id="rating-link" class="code" href="[^"]*?(/r/[\w-]+)"', r.text)
        assert link, "no rating link after registration"
        return page_url, link.group(1)

    def start_session(self, study_url: str) -> str:
        r = self.get(f"{study_url}/sessions/new")
        page = r.context["page"]  # type: ignore[attr-defined]
        groups = {
            f"group_{pid}": str(i // page.group_size)
            for i, (pid, _code) in enumerate(page.participants[: page.n_groups * page.group_size])
        }
        r = self.post(f"{study_url}/sessions", {"session_date": "2026-12-13", **groups})
        assert r.status_code == 303, r.text
        return r.headers["location"]

    def mark_all(self, session_url: str, status: str = "completed") -> None:
        page = self.get(session_url).context["page"]  # type: ignore[attr-defined]
        for row in page.rows:
            r = self.post(f"/console/trials/{row.trial_id}/mark",
                          {"status": status, "outcome": "reached_goal",
                           "notes": f"trial {row.seq + 1}"})
            assert r.status_code == 303, r.text


def login(client: TestClient, username: str = "exp", password: str = PASSWORD) -> Console:
    """Log ``client`` in through the console's login form."""
    r = client.get("/login")
    r = client.post("/login", data={"username": username, "password": password,
                                    "csrf_token": csrf_of(r.text), "next": "/console"},
                    follow_redirects=False)
    assert r.status_code == 303, r.text
    return Console(client=client, csrf=csrf_of(client.get("/console").text))


def rate_block(client: TestClient, token_path: str, block_id: int, values: dict[str, int],
               cid: str) -> None:
    """Submit one rating screen the way rating.js does (one POST, every item of the block)."""
    token = token_path.rsplit("/", 1)[1]
    r = client.post(f"/api/p/{token}/blocks/{block_id}/ratings",
                    json={"values": values, "client_submission_id": cid})
    assert r.status_code == 200, r.text


def lidar_scan(
    robot_xy: Any, ped_pos_m: Any, ped_vel_mps: Any, rng: Any = None, **kwargs: Any
) -> tuple[Any, Any]:
    """A simulated scan for planner tests: ``(points (M, 2), velocity of the person hit (M, 2))``.

    :func:`planners.sim.lidar.simulate_scan` (the one LiDAR simulator) plus the hit
    pedestrians' velocities, as the simulator's ``true`` velocity mode gives them.
    """
    import numpy as np

    from planners.sim.lidar import simulate_scan

    points, hit = simulate_scan(robot_xy, ped_pos_m, rng=rng, **kwargs)
    return points, np.asarray(ped_vel_mps, dtype=float).reshape(-1, 2)[hit]


def make_traj(tracks: dict[int, tuple[int, Any]], dt_s: float = 0.1) -> Any:
    """Trajectories from ``{ped_id: (first_frame, (k, 2) positions)}``; finite-difference v."""
    import numpy as np

    from planners.types import Trajectories

    rows = []
    for pid, (f0, pos) in tracks.items():
        pos = np.asarray(pos, float)
        vel = np.gradient(pos, dt_s, axis=0) if len(pos) > 1 else np.zeros_like(pos)
        rows += [(f0 + k, pid, *pos[k], *vel[k]) for k in range(len(pos))]
    a = np.array(sorted(rows, key=lambda r: (r[0], r[1])), dtype=float).reshape(-1, 6)
    return Trajectories(
        "test", dt_s, a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:4], a[:, 4:6]
    )


def line(p0: Any, p1: Any, n: int) -> Any:
    """(n, 2) points evenly from ``p0`` to ``p1`` (both included)."""
    import numpy as np

    return np.linspace(np.asarray(p0, float), np.asarray(p1, float), n)
