"""The power report from a study database made by the study app's own services: the pilot,
hand-derived N, the command line and the console pages."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.stats.power import FAMILY, PowerOptions
from studyapp.reports.power import build_power_report, study_pilot
from tests.analysis.report_fixtures import REAL_RATINGS, read_cells, study_database

SMALL = PowerOptions(n_max=10, reps=100, n_boot=5, boot_reps=40)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, int, Path]:
    path = tmp_path_factory.mktemp("power") / "study.db"
    database, study_id = study_database(path)
    return database, study_id, path


def test_pilot_is_the_paired_differences(study: tuple[object, int, Path]) -> None:
    database, study_id, _ = study
    with database.read() as s:  # type: ignore[attr-defined]
        real, used = study_pilot(session=s, study_id=study_id)
        sim, used_sim = study_pilot(session=s, study_id=study_id, cohort="simulated")
    assert used == "real" and used_sim == "simulated"
    assert real.tests == ("cross / naturalness", "cross / comfort", "flow / naturalness",
                          "flow / comfort")
    assert len(real.participants) == 6 and all(not c.startswith("SIM-")
                                               for c in real.participants)
    # participants in code order = registration order of REAL_RATINGS' columns
    for j, (scenario, item) in enumerate((("cross", "naturalness"), ("cross", "comfort"),
                                          ("flow", "naturalness"), ("flow", "comfort"))):
        d = np.subtract(REAL_RATINGS[(scenario, "edge-mpc")][item],
                        REAL_RATINGS[(scenario, "crowdattn-rl")][item])
        assert real.values[:, j].tolist() == d.tolist()
    assert (sim.values == 2).all()  # simulated: edge-mpc 6, crowdattn-rl 4 everywhere


def test_power_numbers_by_hand(study: tuple[object, int, Path], tmp_path: Path) -> None:
    database, study_id, _ = study
    # real pilot: cross / naturalness differences 3, 3, 1, 4, 2, 3 are all positive, so every
    # resampled study has T- = 0 and exact p = 2/2^N, the smallest p possible; flow / comfort
    # is all zeros (no p, out of the family). Holm multiplies that p by the number m of tests
    # with a p: m = 3 unless cross / comfort (0, 1, 0, 1, 1, 0) and flow / naturalness
    # (0, 1, 0, -1, 0, 0) are all zeros too, i.e. all N drawn from participants 1, 3, 6
    # (chance 1/2^N), then m = 1. Rejects iff m * 2/2^N < 0.05: never for N <= 5, with chance
    # 1/64 at N = 6 (m = 1 only), always from N = 7 (6/128 < 0.05).
    path, plan = build_power_report(database, study_id, tmp_path / "power.html", options=SMALL)
    need = plan.result.needed.set_index("test")
    assert need.loc["cross / naturalness", "n_needed"] == 7
    assert need.loc["flow / comfort", "n_needed"] == np.inf
    curve = plan.result.curve
    cn = curve[curve["test"] == "cross / naturalness"].set_index("n")
    assert (cn.loc[4:5, "power"] == 0).all() and (cn.loc[7:, "power"] == 1).all()
    assert cn.loc[6, "ci_low"] <= 1 / 64 <= cn.loc[6, "ci_high"]
    assert (curve[curve["test"] == "flow / comfort"]["power"] == 0).all()
    html = path.read_text(encoding="utf-8")
    start = html.index('id="needed-table"')
    cells = read_cells(html[start:html.index("</table>", start)]).cells
    assert [c["data-v"] for c in cells if c.get("data-stat") == "n_needed"][0] == "7.0"
    assert 'id="simulated-note"' not in html and html.count("<img") == 1
    # simulated pilot: all differences +2 in the 4 tests: Holm over 4, 8/2^N < 0.05 from N = 8
    _p, sim = build_power_report(database, study_id, tmp_path / "sim.html", options=SMALL,
                                 cohort="simulated")
    assert set(sim.result.needed["n_needed"]) == {8.0}
    assert sim.simulated and 'id="simulated-note"' in (tmp_path / "sim.html").read_text()
    boot = sim.result.needed.set_index("test").loc[FAMILY]
    assert boot["boot_low"] == boot["boot_high"] == 8  # every bootstrap pilot is all +2


def test_no_ratings_and_unknown_study_are_clear_errors(tmp_path: Path) -> None:
    from studyapp.core.db import Database, make_engine
    from studyapp.errors import NotFound
    from tests.factories import migrated_db, seed_study, sqlite_url

    path = migrated_db(tmp_path / "empty.db")
    database = Database(make_engine(sqlite_url(path)))
    with database.write() as s:
        study_id = seed_study(s).study.id or 0
    with pytest.raises(AnalysisError, match=f"study {study_id} has no ratings"):
        build_power_report(database, study_id, tmp_path / "p.html", options=SMALL)
    with pytest.raises(NotFound, match="study 99 not found"):
        build_power_report(database, 99, tmp_path / "p.html", options=SMALL)
    database.dispose()
    url = sqlite_url(path)
    cli = [sys.executable, "-m", "crowdnav.cli", "report", "power", "--db", url, "--reps", "50",
           "--boot", "0", "--n-max", "8", "--out", str(tmp_path / "x.html")]
    res = subprocess.run([*cli, "--study", str(study_id)], capture_output=True, text=True,
                         check=False)
    assert res.returncode == 2 and "has no ratings" in res.stderr
    res = subprocess.run([*cli, "--study", "99"], capture_output=True, text=True, check=False)
    assert res.returncode == 2 and "study 99 not found" in res.stderr


def test_command_line(study: tuple[object, int, Path], tmp_path: Path) -> None:
    from tests.factories import sqlite_url

    _db, study_id, path = study
    out = tmp_path / "power.html"
    res = subprocess.run(
        [sys.executable, "-m", "crowdnav.cli", "report", "power", "--db", sqlite_url(path),
         "--study", str(study_id), "--reps", "100", "--boot", "5", "--n-max", "10",
         "--out", str(out)], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert "cross / naturalness: N for 80% power = 7" in res.stdout
    assert "flow / comfort: N for 80% power = > 10" in res.stdout
    assert out.exists() and 'id="power-table"' in out.read_text(encoding="utf-8")


def test_console_pages(study: tuple[object, int, Path]) -> None:
    from fastapi.testclient import TestClient

    from studyapp.main import create_app
    from studyapp.models import Role
    from tests.factories import login, make_experimenter, make_settings

    _db, study_id, path = study
    app = create_app(make_settings(path))
    with app.state.database.write() as s:
        make_experimenter(s, username="planner", role=Role.admin)
        make_experimenter(s, username="stranger", role=Role.experimenter)
    with TestClient(app) as client:
        outsider = login(client, username="stranger")  # not a member of the study: 404
        for page_url in ("power", "prereg"):
            r = outsider.get(f"/console/studies/{study_id}/{page_url}?reps=100&boot=0")
            assert r.status_code == 404
        client.cookies.clear()
    with TestClient(app) as client:
        console = login(client, username="planner")
        page = console.get(f"/console/studies/{study_id}").text
        for href in (f"/console/studies/{study_id}/power\"",
                     f"/console/studies/{study_id}/prereg\""):
            assert href in page
        base = f"/console/studies/{study_id}"
        view = console.get(f"{base}/power?reps=100&boot=0")
        assert view.status_code == 200 and 'id="needed-table"' in view.text
        md = console.get(f"{base}/prereg?format=md&download=1&reps=100&boot=0")
        assert md.status_code == 200 and md.headers["content-type"].startswith("text/markdown")
        assert md.headers["content-disposition"].startswith("attachment")
        assert "| H1 | cross | naturalness |" in md.text
        html = console.get(f"{base}/prereg?reps=100&boot=0")
        assert html.status_code == 200 and 'id="hypotheses-table"' in html.text
        bad = console.get(f"{base}/power?reps=1")
        assert bad.status_code == 422 and "reps" in bad.text
        assert console.get("/console/studies/999/power?reps=100&boot=0").status_code == 404
        assert console.get("/console/studies/999/prereg").status_code == 404
