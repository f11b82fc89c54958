"""Per-run telemetry: one sample per control step, events, batches with ``seq`` from 0.

A :class:`TelemetryRecorder` collects a run's samples and events and closes a batch every
``batch_steps`` samples (2, i.e. 0.2 s at 10 Hz) and at the run's end; each batch goes to the spool
(:class:`planners.agent.spool.TelemetrySpool`) before the sender is woken. The JSON shapes are
those of ``docs/robot-link.md`` ("Telemetry").
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from planners.agent.backends.base import People, RobotObservation
from planners.agent.spool import TelemetrySpool
from planners.types import Action, UnicycleAction

__all__ = ["SampleListener", "TelemetryRecorder", "downsample_scan", "make_sample", "polygons"]

_log = logging.getLogger(__name__)

SampleListener = Callable[[dict[str, Any]], None]
"""Called on the control thread with each sample dict (not to be changed): it must return at
once (hand the sample to a thread of its own, e.g. :class:`planners.agent.foxglove_live.
FoxgloveLive`); what it raises is logged, never passed to the control loop."""

EVENT_KINDS: tuple[str, ...] = (
    "start", "goal", "collision", "timeout", "stop", "estop", "link_lost", "resumed", "error",
    "interrupted", "paused", "left_field", "stuck",
)


def _r(x: float) -> float:
    return round(float(x), 4)


def polygons(shapes: np.ndarray | None) -> list[list[list[float]]]:
    """(S, V, 2) group spaces -> ``[[[x, y], ...], ...]`` (mm), repeated closing vertices
    (padding of shorter polygons) removed."""
    if shapes is None:
        return []
    out = []
    for poly in np.asarray(shapes, float).reshape(-1, *np.shape(shapes)[-2:]):
        keep = np.r_[True, np.any(np.abs(np.diff(poly, axis=0)) > 1e-9, axis=1)]
        out.append([[round(float(x), 3), round(float(y), 3)] for x, y in poly[keep]])
    return out


def downsample_scan(points_m: np.ndarray | None, max_points: int) -> list[list[float]] | None:
    """At most ``max_points`` of the (M, 2) scan, evenly strided in ray order (cm)."""
    if points_m is None:
        return None
    pts = np.asarray(points_m, float).reshape(-1, 2)
    stride = max(1, math.ceil(pts.shape[0] / max_points))
    return [[round(float(x), 2), round(float(y), 2)] for x, y in pts[::stride]]


def make_sample(
    *,
    k: int,
    obs: RobotObservation,
    action: Action,
    step_ms: float | None,
    groups: list[list[list[float]]],
    people: People,
    scan: list[list[float]] | None,
) -> dict[str, Any]:
    """One ``Sample`` (docs/robot-link.md): the observation ``obs`` of step ``k`` and the
    command sent at that step; ``step_ms`` None where the planner did not run.

    ``people`` are the people the planner was given (tracked: scan-cluster centroids, an
    external tracker's, or the simulator's with ``ground_truth_people``); ``people_truth``
    are the simulator's people (``obs.people_truth``: ground truth, the centre of each
    person) as ``[id, x, y, vx, vy]`` rows, None where the robot has no ground truth (a real
    robot, a bag)."""
    cmd = (
        [action.v_mps, action.omega_radps]
        if isinstance(action, UnicycleAction)
        else [action.vx_mps, action.vy_mps]
    )
    return {
        "k": int(k),
        "t_s": _r(obs.t_s),
        "pose": [_r(v) for v in obs.pose],
        "vel": [_r(v) for v in obs.vel_mps],
        "cmd": [_r(v) for v in cmd],
        "cmd_kind": action.kind,
        "step_ms": None if step_ms is None else round(float(step_ms), 3),
        "groups": groups,
        "people": people.rows(),
        "people_truth": None if obs.people_truth is None else obs.people_truth.rows(),
        "scan": scan,
    }


class TelemetryRecorder:
    """Batches one run's telemetry into the spool.

    Parameters
    ----------
    run_id : the run.
    url : the app's telemetry URL; None records nothing (a run without an app).
    spool : where batches go.
    batch_steps : samples per batch.
    on_batch : called after each batch is spooled (wakes the sender).
    listeners : each called with every sample (:data:`SampleListener`).
    """

    def __init__(self, run_id: str, url: str | None, spool: TelemetrySpool | None,
                 batch_steps: int, on_batch: Callable[[], None] = lambda: None, *,
                 listeners: Sequence[SampleListener] = ()) -> None:
        self.run_id = run_id
        self.url = url
        self.spool = spool
        self.batch_steps = max(1, int(batch_steps))
        self.on_batch = on_batch
        self.listeners = tuple(listeners)
        self.seq = 0
        self.n_samples = 0
        self._samples: list[dict[str, Any]] = []
        self._events: list[dict[str, Any]] = []

    def event(self, t_s: float, kind: str, detail: str = "") -> None:
        if kind not in EVENT_KINDS:
            raise ValueError(f"unknown event kind {kind!r}")
        self._events.append({"t_s": _r(t_s), "kind": kind, "detail": detail[:2000]})

    def sample(self, sample: dict[str, Any], *, live_scan: list[list[float]] | None = None
               ) -> None:
        """Record ``sample``; listeners get it too, with ``live_scan`` as its ``scan`` when the
        run does not record scans (a live viewer sees the scan; the stored data does not
        depend on whether someone watches)."""
        self._samples.append(sample)
        self.n_samples += 1
        shown = sample if live_scan is None or sample.get("scan") is not None else {
            **sample, "scan": live_scan}
        for listener in self.listeners:
            try:
                listener(shown)
            except Exception:  # a viewer's fault must not reach the control loop
                _log.exception("sample listener %r failed at k=%s", listener, sample.get("k"))
        if len(self._samples) >= self.batch_steps:
            self.flush()

    def flush(self) -> None:
        """Close the current batch (if it holds anything) and spool it."""
        if not (self._samples or self._events):
            return
        batch = {"run_id": self.run_id, "seq": self.seq, "samples": self._samples,
                 "events": self._events}
        self._samples, self._events = [], []
        if self.url is not None and self.spool is not None:
            self.spool.put(run_id=self.run_id, seq=self.seq, url=self.url, batch=batch)
            self.on_batch()
        self.seq += 1
