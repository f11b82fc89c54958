"""Latency bounds that hold on a busy machine: scaled by a baseline measured in the same test.

A wall-clock bound such as "the robot stops within 1.0 s + one 0.1 s step" is the rule on an
idle machine; on a shared CI machine (8 busy processes on 2 cores) every thread gets a fraction
of a core, and the same code takes several times longer. :func:`load_factor` measures that
fraction now, in this test: a CPU-bound piece of Python runs ``wall / thread CPU time`` times
slower than its own CPU time when other threads and processes compete for the cores (1.0 on an
idle machine, ~5 at 8 busy processes on 2 cores). :func:`scaled_s` turns a rule's nominal
bound into one for this machine: the time the rule allows (a time-out, which the code measures
on the wall clock and does not get longer) plus the allowed processing slack times the factor.

    factor = load_factor()
    ...
    assert stop_s <= scaled_s(HEARTBEAT_TIMEOUT_S, slack_s=STEP_S + 0.05, factor=factor)

Only bounds on latency (an upper bound) scale; a lower bound ("not before the time-out") is a
rule of the code under test and stays exact.
"""

from __future__ import annotations

import statistics
import time

__all__ = ["load_factor", "scaled_s"]


def _spin(cpu_s: float) -> float:
    """Burn ``cpu_s`` of this thread's CPU time; the wall time it took."""
    w0, c0 = time.perf_counter(), time.thread_time()
    x = 0
    while time.thread_time() - c0 < cpu_s:
        for i in range(200):
            x += i
    return time.perf_counter() - w0


def load_factor(tries: int = 5, cpu_s: float = 0.02) -> float:
    """How many times its CPU time a CPU-bound loop takes on the wall clock here, now (>= 1).

    The median over ``tries`` loops of ``cpu_s`` thread CPU time each (0.1 s of CPU in all
    by default): ``wall / cpu``. It counts every wait a thread of this process sees: other
    processes on the cores and other threads holding the GIL.
    """
    ratios = [_spin(cpu_s) / cpu_s for _ in range(tries)]
    return max(1.0, statistics.median(ratios))


def scaled_s(allowed_s: float, *, slack_s: float, factor: float) -> float:
    """A latency bound for this machine: ``allowed_s`` (a time-out of the code under test, on
    the wall clock) plus the processing ``slack_s`` of an idle machine times ``factor``
    (:func:`load_factor`, measured in the same test), and twice that for the scheduler's tail."""
    return allowed_s + 2.0 * slack_s * max(1.0, factor)
