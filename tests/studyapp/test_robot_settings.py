"""The study's robot settings over the JSON API: reading them before any are configured is a
404 naming the study (a read of a missing resource); the operations that need a robot keep
their 422 naming ``agent_url``; once configured the answer never carries the token."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.factories import Console, Seeded

TOKEN = "s3cret-robot-token"


def test_reading_an_unconfigured_robot_is_a_404_naming_the_study(admin_client: TestClient,
                                                                  seeded: Seeded) -> None:
    sid = seeded.study.id
    r = admin_client.get(f"/api/studies/{sid}/robot")
    assert r.status_code == 404, r.text
    assert r.json() == {"detail": f"study {sid} has no robot configured yet (PUT its agent_url "
                                  "and token first)"}
    # an unknown study stays the plain 404 of its id
    missing = admin_client.get("/api/studies/999999/robot")
    assert missing.status_code == 404 and missing.json() == {"detail": "study 999999 not found"}


def test_operations_that_need_the_robot_keep_their_422_then_the_robot_reads_back(
        admin_client: TestClient, seeded: Seeded) -> None:
    sid = seeded.study.id
    check = admin_client.post(f"/api/studies/{sid}/robot/check")
    assert check.status_code == 422, check.text
    assert check.json()["detail"][0]["loc"] == ["body", "agent_url"]
    put = admin_client.put(f"/api/studies/{sid}/robot",
                           json={"agent_url": "http://127.0.0.1:8100/", "token": TOKEN})
    assert put.status_code == 200, put.text
    r = admin_client.get(f"/api/studies/{sid}/robot")
    assert r.status_code == 200
    body = r.json()
    assert body["agent_url"] == "http://127.0.0.1:8100" and body["has_token"] is True
    assert TOKEN not in r.text


def test_console_robot_form_with_an_address_too_long_is_a_422_page_and_keeps_the_stored_one(
        console: Console) -> None:
    study_url = console.create_paper_study()
    robot_url = f"{study_url}/robot"
    ok = console.post(robot_url, {"agent_url": "http://127.0.0.1:8100/", "token": TOKEN})
    assert ok.status_code == 303, ok.text
    long_url = "http://127.0.0.1:8100/" + "a" * 500  # the model's max_length is 500
    r = console.post(robot_url, {"agent_url": long_url, "token": TOKEN})
    assert r.status_code == 422, r.text[:500]
    assert "500 characters" in r.text  # pydantic's message, shown beside the field
    page = console.get(robot_url).text
    assert 'value="http://127.0.0.1:8100"' in page and long_url not in page
    too_long_token = console.post(robot_url, {"agent_url": "http://127.0.0.1:8101",
                                              "token": "t" * 201})
    assert too_long_token.status_code == 422
    assert 'value="http://127.0.0.1:8100"' in console.get(robot_url).text
