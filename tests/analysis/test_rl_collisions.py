"""analysis.rl_collisions: the contact step of hand-made episodes, and a real rerun."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.rl_collisions import anatomy

DT = 0.1


def _episode(robot_v: tuple[float, float], people: list[tuple[tuple[float, float],
                                                          tuple[float, float]]], steps: int = 20):
    """Robot from the origin at ``robot_v``; each person (end position at the last step,
    velocity). Returns the recorded arrays of ``run_episode``."""
    t = np.arange(steps + 1)[:, None] * DT
    robot = t * np.asarray(robot_v)
    rows_step, rows_id, rows_xy = [], [], []
    for k, (end, v) in enumerate(people):
        xy = np.asarray(end) + (t - steps * DT) * np.asarray(v)
        rows_step.append(np.arange(steps + 1))
        rows_id.append(np.full(steps + 1, k + 1))
        rows_xy.append(xy)
    return (robot, np.concatenate(rows_step), np.concatenate(rows_id), np.concatenate(rows_xy))


def test_robot_drives_into_a_standing_person_ahead() -> None:
    # robot at 1.5 m/s along +x for 2 s (ends at x = 3.0); a person standing at (3.4, 0)
    a = anatomy(*_episode((1.5, 0.0), [((3.4, 0.0), (0.0, 0.0))]), dt_s=DT)
    assert a["speed_mps"] == pytest.approx(1.5)
    assert a["closing_mps"] == pytest.approx(1.5)
    assert a["robot_drove_in"] and a["relation"] == "standing" and not a["squeeze"]
    assert a["dist_m"] == pytest.approx(0.4)
    assert a["dist_1s_m"] == pytest.approx(3.4 - 1.5)  # robot at x = 1.5 one second before


def test_person_walks_into_a_stopped_robot_from_behind() -> None:
    # robot crawled +x at 0.1 m/s; a person comes from -x at 1.2 m/s and ends 0.3 m behind it
    robot_end = 0.2
    a = anatomy(*_episode((0.1, 0.0), [((robot_end - 0.3, 0.0), (1.2, 0.0))]), dt_s=DT)
    assert not a["robot_drove_in"] and a["relation"] == "from behind"
    assert a["person_closing_mps"] == pytest.approx(1.2)


@pytest.mark.parametrize(("v", "relation"), [((-1.0, 0.0), "oncoming"), ((1.0, 0.0),
                                              "ahead, same way"), ((0.0, 1.0), "crossing")])
def test_relation_of_a_person_ahead(v: tuple[float, float], relation: str) -> None:
    a = anatomy(*_episode((1.5, 0.0), [((3.4, 0.0), v)]), dt_s=DT)
    assert a["relation"] == relation


def test_two_people_within_a_metre_is_a_squeeze() -> None:
    a = anatomy(*_episode((1.0, 0.0), [((2.4, 0.3), (0.0, 0.0)), ((2.2, -0.8), (0.0, 0.0)),
                                        ((5.0, 0.0), (0.0, 0.0))]), dt_s=DT)
    assert a["squeeze"] and a["dist_m"] == pytest.approx(np.hypot(0.4, 0.3))
