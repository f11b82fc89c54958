"""Metrics of one robot trajectory (duration driving and paused apart, path length, minimum
distances to the true and tracked people, step times): one rule, used by the study app's run
metrics (:func:`studyapp.services.robot.run_metrics`) and by the matching simulation
(:mod:`analysis.matching`), so it sits in the library under both.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

#: event kinds that end a run (the keys of ``studyapp.models.robot.TERMINAL_EVENTS``, which
#: maps each to the run's state; a test checks both name the same kinds)
TERMINAL_KINDS = frozenset({"goal", "collision", "timeout", "stop", "estop", "error",
                            "left_field", "stuck", "interrupted"})
#: events that pause a run (the agent's link loss; ``paused``: any other pause it reports)
PAUSE_EVENTS = frozenset({"link_lost", "paused"})
#: events that end a pause (a terminal event ends it too)
RESUME_EVENTS = frozenset({"resumed"})


def min_distance(xy_m: np.ndarray, people: Sequence[Sequence[Sequence[float]] | None]
                 ) -> float | None:
    """Smallest robot-centre to person-centre distance (m) over the steps.

    ``xy_m`` (N, 2) robot positions; ``people[i]`` the people at step i as
    ``[id, x, y, vx, vy]`` rows (empty or None: nobody known at that step). None when no
    step has anyone."""
    best = np.inf
    for i, rows in enumerate(people):
        if rows:
            pos = np.asarray(rows, dtype=float)[:, 1:3]
            best = min(best, float(np.linalg.norm(pos - xy_m[i], axis=1).min()))
    return None if not np.isfinite(best) else best


def paused_time(events: Sequence[tuple[float, str]], *, t0_s: float, t1_s: float) -> float:
    """Seconds of ``[t0_s, t1_s]`` the run spent paused: from a :data:`PAUSE_EVENTS` event to
    the next :data:`RESUME_EVENTS` or :data:`TERMINAL_KINDS` event, or to ``t1_s`` (the last
    sample) if none follows. ``events`` are ``(t_s, kind)`` in time order."""
    total, since = 0.0, None
    for t, kind in sorted(events, key=lambda e: e[0]):
        t = min(max(float(t), t0_s), t1_s)
        if kind in PAUSE_EVENTS:
            since = t if since is None else since
        elif since is not None and (kind in RESUME_EVENTS or kind in TERMINAL_KINDS):
            total, since = total + t - since, None
    if since is not None:
        total += t1_s - since
    return total


def path_metrics(*, t_s: np.ndarray, xy_m: np.ndarray, people: list[list[Any]],
                 step_ms: np.ndarray, people_truth: Sequence[list[Any] | None] | None = None,
                 events: Sequence[tuple[float, str]] = ()) -> dict[str, float | None]:
    """Metrics of one trajectory.

    Parameters
    ----------
    t_s : (N,) seconds.
    xy_m : (N, 2) robot positions, metres.
    people : ``people[i]`` the tracked people at step i (what the planner was given: the
        scan's cluster centroids, unless told otherwise) as ``[id, x, y, vx, vy]`` rows.
    step_ms : (N,) planner step times (NaN where unknown).
    people_truth : ``people_truth[i]`` the simulator's people at step i (same rows; None where
        the step has no ground truth); None: no ground truth at all.
    events : the run's ``(t_s, kind)`` events (pauses, see :func:`paused_time`).

    Returns
    -------
    ``duration_s`` (last - first time) = ``driving_s`` + ``paused_s``; ``path_length_m`` (sum
    of segment lengths); ``min_dist_true_people_m`` (smallest robot-centre to true
    person-centre distance; None without ground truth) and ``min_dist_tracked_people_m``
    (the same to the tracked people; None without any); ``step_ms_mean/p95/max`` (None
    without any).
    """
    n = len(t_s)
    duration = float(t_s[-1] - t_s[0]) if n else 0.0
    paused = paused_time(events, t0_s=float(t_s[0]), t1_s=float(t_s[-1])) if n else 0.0
    out: dict[str, float | None] = {"duration_s": duration, "driving_s": duration - paused,
                                    "paused_s": paused}
    out["path_length_m"] = float(np.linalg.norm(np.diff(xy_m, axis=0), axis=1).sum()) \
        if n > 1 else 0.0
    out["min_dist_true_people_m"] = (min_distance(xy_m, people_truth)
                                     if people_truth is not None else None)
    out["min_dist_tracked_people_m"] = min_distance(xy_m, people)
    st = step_ms[np.isfinite(step_ms)] if len(step_ms) else step_ms
    out["step_ms_mean"] = float(st.mean()) if len(st) else None
    out["step_ms_p95"] = float(np.percentile(st, 95)) if len(st) else None
    out["step_ms_max"] = float(st.max()) if len(st) else None
    return out
