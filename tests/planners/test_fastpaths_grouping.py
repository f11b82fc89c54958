"""The dense small-input grouping kernel gives scikit-learn's nested-DBSCAN labels exactly.

``group_labels`` runs :func:`planners.grouping._nested_dense_kernel` (compiled) below
``_DENSE_MAX_POINTS`` entities; the sorting / k-d tree path (:func:`_nested_sorted`) serves
larger inputs. Both must give the same labels, numbered by first member.
"""

from __future__ import annotations

import numpy as np
import pytest

from planners.grouping import (
    _DENSE_MAX_POINTS,
    GroupingParams,
    _nested_dense,
    _nested_dense_kernel,
    _nested_sorted,
    group_labels,
)
from tests.planners.test_grouping import random_crowd, same_partition, sklearn_nested

PARAMS = [
    GroupingParams.for_scene("eth"),
    GroupingParams.for_scene("univ"),
    GroupingParams.for_scene("eth", lidar=True),
    GroupingParams(angle_deg=70.0, speed_mps=0.3, pos_m=0.8, slow_mps=0.0),  # eps >= 1 rad
]


def _first_member_numbering(labels: np.ndarray) -> bool:
    _, first = np.unique(labels, return_index=True)
    return bool(np.all(labels[np.sort(first)] == np.arange(first.size)))


@pytest.mark.parametrize("params", PARAMS, ids=["eth", "univ", "eth-lidar", "wide"])
def test_dense_kernel_matches_sklearn_and_the_sorted_path(params: GroupingParams) -> None:
    assert _nested_dense is not None  # numba is a dependency
    rng = np.random.default_rng(int(params.angle_deg * 10 + params.pos_m * 7))
    for _ in range(60):
        n = int(rng.integers(1, _DENSE_MAX_POINTS))
        pos, vel = random_crowd(rng, n)
        ours = group_labels(pos, vel, params)
        np.testing.assert_array_equal(ours, _nested_sorted(pos, vel, params))
        assert same_partition(ours, sklearn_nested(pos, vel, params))
        assert _first_member_numbering(ours)


def _edge_cases() -> list[tuple[str, np.ndarray, np.ndarray]]:
    heading = np.deg2rad([179.0, -179.0, 178.0, -90.0])  # a group straddling +-pi
    return [
        ("one", np.array([[1.0, 2.0]]), np.array([[1.0, 0.0]])),
        ("all slow", np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]]), np.zeros((3, 2))),
        ("duplicates", np.zeros((4, 2)), np.tile([[1.2, 0.1]], (4, 1))),
        ("exactly eps apart", np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [6.5, 0.0]]),
         np.tile([[1.0, 0.0]], (4, 1))),
        ("speed exactly eps", np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]),
         np.array([[0.6, 0.0], [1.6, 0.0], [2.7, 0.0]])),
        ("wraps around pi", np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.5, 0.0]]),
         1.3 * np.stack([np.cos(heading), np.sin(heading)], axis=1)),
        ("slow and moving side by side", np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]),
         np.array([[0.49, 0.0], [0.51, 0.0], [0.0, 0.0]])),
        ("chain through the middle", np.array([[0.0, 0.0], [9.0, 0.0], [3.0, 0.0], [6.0, 0.0],
                                               [1.5, 0.0], [4.5, 0.0], [7.5, 0.0]]),
         np.tile([[0.0, 1.0]], (7, 1))),
    ]


@pytest.mark.parametrize(("name", "pos", "vel"), _edge_cases(), ids=lambda v: v
                         if isinstance(v, str) else "")
def test_dense_kernel_edge_cases(name: str, pos: np.ndarray, vel: np.ndarray) -> None:
    for params in PARAMS:
        ours = group_labels(pos, vel, params)
        np.testing.assert_array_equal(ours, _nested_sorted(pos, vel, params), err_msg=name)
        assert same_partition(ours, sklearn_nested(pos, vel, params)), name


def test_hand_computed_groups() -> None:
    # a pair walking together, a third person 2.5 m away walking the same way (own group),
    # one walking the other way beside the pair, and two standing people 1 m apart
    pos = np.array([[0.0, 0.0], [0.0, 0.8], [2.5, 0.0], [0.5, 0.4], [10.0, 0.0], [11.0, 0.0]])
    vel = np.array([[1.2, 0.0], [1.2, 0.1], [1.2, 0.0], [-1.2, 0.0], [0.1, 0.0], [0.0, 0.0]])
    expected = np.array([0, 0, 1, 2, 3, 3])
    np.testing.assert_array_equal(group_labels(pos, vel), expected)
    eps = np.array([np.deg2rad(30.0), 1.0, 2.0, 0.5])
    # the plain-Python kernel (not compiled) agrees
    np.testing.assert_array_equal(_nested_dense_kernel(pos, vel, eps), expected)


def test_non_contiguous_inputs() -> None:
    rng = np.random.default_rng(3)
    pos, vel = random_crowd(rng, 30)
    wide = np.concatenate([pos, vel], axis=1)
    ours = group_labels(wide[:, :2], wide[:, 2:])
    np.testing.assert_array_equal(ours, group_labels(pos.copy(), vel.copy()))
