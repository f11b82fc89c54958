"""The whole field study in a real browser (Debian's headless Chromium via Playwright).

A real uvicorn server on 127.0.0.1 (free port, its own migrated SQLite file) runs the app;
the experimenter logs in, creates the paper's study, registers 6 participants, starts the
session (3 groups of 2), marks the 12 trials; the 6 participants rate all 4 blocks from 6
phone-sized browser contexts (one of them offline for a while: its submission is queued,
not "saved", until it is back online); the console then shows the study complete, and the
study's bundle of this run is downloaded and checked: participants (demographics, consent
version and time), trials (Start/End times, outcomes), ratings as entered, the balanced order.
Screenshots of each stage go to ``test-artifacts/browser/``.

Skipped when /usr/bin/chromium or Playwright is missing; with ``CROWDNAV_REQUIRE_BROWSER=1``
(CI) either one missing fails the run instead.
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from tests.browser import HANG_GUARD_MS, chromium, require_browser

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "browser"
PHONE = {"viewport": {"width": 390, "height": 844}, "device_scale_factor": 2,
         "is_mobile": True, "has_touch": True}
DESKTOP = {"viewport": {"width": 1280, "height": 900}}
AGE_ANSWERS = ("18-24", "35-44", "65+")  # participants 0, 2, 4 answer the age band

pytestmark = pytest.mark.browser

# The declared capability is "Chromium and Playwright installed". Outside CI its absence
# skips the module; with CROWDNAV_REQUIRE_BROWSER=1 (CI) it fails collection instead.
require_browser()



@pytest.fixture
def served(live_server: str, database) -> str:
    """The backend's ``live_server`` (real uvicorn on 127.0.0.1, its own migrated SQLite
    file) with the console accounts added."""
    from tests.factories import add_console_accounts

    add_console_accounts(database)
    return live_server


@pytest.fixture
def browser() -> Iterator[object]:
    with chromium() as b:
        yield b


def _shot(page, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def _rate(page, order: int, naturalness: int, comfort: int) -> None:
    sec = page.locator(f'.rate-block[data-block="{order}"]')
    sec.locator(f'input[name="naturalness"][value="{naturalness}"] + span').click()
    sec.locator(f'input[name="comfort"][value="{comfort}"] + span').click()
    sec.locator("button.rate-submit").click()


def test_paper_study_in_the_browser(served, browser):
    from tests.factories import PASSWORD

    base = served
    desk = browser.new_context(**DESKTOP)
    desk.set_default_timeout(HANG_GUARD_MS)
    page = desk.new_page()

    # ---- login (redirected there from the console)
    page.goto(f"{base}/console")
    assert page.url.startswith(f"{base}/login")
    page.fill("#username", "exp")
    page.fill("#password", PASSWORD)
    _shot(page, "01-login")
    page.click("button[type=submit]")
    page.wait_for_url(f"{base}/console")

    # ---- create the paper's study (the form is prefilled with the protocol)
    page.click("text=Create a study")
    assert page.input_value("#conditions") == "edge-mpc, crowdattn-rl"
    assert page.input_value("#trials_per_block") == "3"
    page.fill("#name", "Field study, browser test")
    _shot(page, "02-new-study")
    page.click("#study-form button[type=submit]")
    page.wait_for_url(f"{base}/console/studies/*")
    study_url = page.url

    # ---- register 6 participants with consent (half answer the age band); each shows its
    # link and QR once
    links, codes, ages = [], [], {}
    for i in range(6):
        page.goto(study_url)
        page.check("#consent_given")
        if i % 2 == 0:
            page.select_option("#demo_age_band", AGE_ANSWERS[i // 2])
        page.click("#register-form button[type=submit]")
        page.wait_for_selector("#rating-qr svg")
        links.append(page.get_attribute("#rating-link", "href"))
        codes.append(page.inner_text("#participant-code").strip())
        if i % 2 == 0:
            ages[codes[-1]] = AGE_ANSWERS[i // 2]
        if i == 0:
            _shot(page, "03-participant-qr")
    assert len(set(links)) == 6 and len(set(codes)) == 6

    # ---- start the session: the default selection forms 3 groups of 2
    page.goto(study_url)
    page.click("text=Start a session")
    page.click("#session-form button[type=submit]")
    page.wait_for_url(f"{base}/console/sessions/*")
    session_url = page.url.split("?")[0]
    assert page.locator("#groups li").count() == 3
    assert "edge-mpc" not in page.inner_text("main")  # blind run sheet
    _shot(page, "04-run-sheet-blind")

    # ---- run the 12 trials from the "next" box: Start, then End with an outcome and notes
    outcomes = {5: "collision", 9: "timeout"}
    for n in range(1, 13):
        page.click(f"#next-trial button:has-text('Start trial {n}')")
        page.wait_for_load_state("load")
        if n == 1:
            _shot(page, "04b-trial-running")
        page.select_option("#next-trial select[name=outcome]",
                           outcomes.get(n, "reached_goal"))
        page.fill("#next-trial input[name=notes]", f"trial {n} ok")
        page.click(f"#next-trial button:has-text('End trial {n}')")
        page.wait_for_load_state("load")
    assert "All trials are marked" in page.inner_text("#next-trial")
    assert page.inner_text("#trials-marked").strip() == "12 / 12"
    page.goto(session_url + "?blind=0")
    _shot(page, "05-run-sheet-marked")

    # the run sheet stays open: its live progress refreshes itself while people rate
    page.goto(session_url)
    assert page.inner_text("#ratings-in").strip() == "0 / 24"

    # ---- 6 participants on their phones; participant 0 is offline for a while
    phones = []
    for i, link in enumerate(links):
        ctx = browser.new_context(**PHONE)
        ctx.set_default_timeout(HANG_GUARD_MS)
        p = ctx.new_page()
        p.goto(link)
        phones.append((ctx, p))
        assert p.locator(".rate-block").count() == 4
        if i == 0:
            _shot(p, "06-phone-rating-form")
    ctx0, p0 = phones[0]
    ctx0.set_offline(True)
    _rate(p0, 0, 6, 5)
    sec0 = p0.locator('.rate-block[data-block="0"]')
    p0.wait_for_selector('.rate-block[data-block="0"][data-state="queued"]')
    assert "Saved" not in sec0.locator(".status").inner_text()
    queued = p0.evaluate("Object.keys(localStorage).filter(k => k.startsWith('crowdnav-'))")
    assert len(queued) == 1
    _shot(p0, "07-phone-offline-queued")
    time.sleep(1.0)  # a retry tick or two while offline changes nothing
    assert sec0.get_attribute("data-state") == "queued"
    ctx0.set_offline(False)
    p0.wait_for_selector('.rate-block[data-block="0"][data-state="saved"]')
    assert "Saved" in sec0.locator(".status").inner_text()
    _shot(p0, "08-phone-back-online-saved")

    # participant 1 submits offline and closes the page; the queue survives in localStorage
    # and is sent when the form is opened again online
    ctx1, p1 = phones[1]
    ctx1.set_offline(True)
    _rate(p1, 0, 3, 4)
    p1.wait_for_selector('.rate-block[data-block="0"][data-state="queued"]')
    p1.close()
    ctx1.set_offline(False)
    p1 = ctx1.new_page()
    p1.goto(links[1])
    p1.wait_for_selector('.rate-block[data-block="0"][data-state="saved"]')
    phones[1] = (ctx1, p1)

    for i, (_ctx, p) in enumerate(phones):
        for order in range(4):
            if i in (0, 1) and order == 0:
                continue
            _rate(p, order, 1 + (i + order) % 7, 7 - i)
            p.wait_for_selector(f'.rate-block[data-block="{order}"][data-state="saved"]')
        p.wait_for_selector("#all-done")
    _shot(phones[1][1], "09-phone-all-done")

    # ---- the run sheet's live progress (no reload) and the study page show completion
    page.wait_for_selector("#session-complete")
    assert page.inner_text("#ratings-in").strip() == "24 / 24"
    page.goto(study_url)
    assert page.inner_text("#study-status") == "study complete"
    _shot(page, "10-study-complete")

    # ---- the exports of this run, downloaded with the experimenter's login
    entered: dict[tuple[str, int, str], int] = {}
    for i, code in enumerate(codes):
        for order in range(4):
            nat, com = {(0, 0): (6, 5), (1, 0): (3, 4)}.get(
                (i, order), (1 + (i + order) % 7, 7 - i))
            entered[(code, order, "naturalness")] = nat
            entered[(code, order, "comfort")] = com
    bundle = page.request.get(study_url.replace("/console/studies/", "/api/studies/")
                              + "/bundle.zip")
    assert bundle.ok and bundle.headers["content-type"] == "application/zip"
    _check_exports(zipfile.ZipFile(io.BytesIO(bundle.body())), codes=codes, ages=ages,
                   outcomes=outcomes, entered=entered)
    for ctx, _p in phones:
        ctx.close()
    desk.close()


def _check_exports(z: zipfile.ZipFile, *, codes: list[str], ages: dict[str, str],
                   outcomes: dict[int, str], entered: dict[tuple[str, int, str], int]) -> None:
    """The bundle holds what the browser did: participants (demographics, consent), the
    trials with Start/End times and outcomes, the ratings as entered, a balanced order."""
    from studyapp import exports

    def table(name: exports.TableName) -> pd.DataFrame:
        csv = exports.read_table(z.read(f"{name}.csv"), table=name, fmt="csv")
        parquet = exports.read_table(z.read(f"{name}.parquet"), table=name, fmt="parquet")
        pd.testing.assert_frame_equal(csv, parquet)
        return csv

    people = table("participants").set_index("participant_code")
    assert sorted(people.index) == sorted(codes)
    assert (people["consent_version"] == "v1").all() and people["consented_at"].notna().all()
    assert people["group_label"].value_counts().to_dict() == {"A": 2, "B": 2, "C": 2}
    for code in codes:
        answers = json.loads(people.loc[code, "demographics"])
        assert answers == ({"age_band": ages[code]} if code in ages else {}), code

    trials = table("trials").sort_values("seq")
    assert len(trials) == 12 and (trials["status"] == "completed").all()
    assert trials["started_at"].notna().all() and trials["ended_at"].notna().all()
    assert (trials["ended_at"] >= trials["started_at"]).all()
    assert list(trials["outcome"]) == [outcomes.get(n, "reached_goal") for n in range(1, 13)]
    assert list(trials["notes"]) == [f"trial {n} ok" for n in range(1, 13)]
    assert (trials["attempts"] == 1).all() and (trials["block_trials_completed"] == 1).all()

    ratings = table("ratings")
    stored = {(r.participant_code, int(r.block_order), r.item): int(r.value)
              for r in ratings.itertuples(index=False)}
    assert stored == entered  # every rating once, as the browser entered it

    # the run sheet's order, balanced in one session: each planner first in one scenario,
    # the two scenarios in opposite planner order
    blocks = trials.drop_duplicates("block_order").sort_values("block_order")
    order = {s: list(g["condition"]) for s, g in blocks.groupby("scenario", sort=False)}
    assert set(order) == {"cross", "flow"}
    assert order["cross"] == order["flow"][::-1]
    assert sorted(o[0] for o in order.values()) == ["crowdattn-rl", "edge-mpc"]
    assert json.loads(z.read("audit_verification.json"))["ok"] is True
