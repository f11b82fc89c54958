"""The DDS robot-sim moves in wall time, as a real base does: when its process is starved (here:
one tick callback that stalls, as a loaded machine does to it), the ticks it missed are caught
up at once, back to back, instead of lost, so the robot covers the distance of the wall time
that passed; of a stall longer than MAX_CATCH_UP_S only that much is caught up.

Counted by the ticks' own arrival times, not by a wall-time bound: after the stall the missed
ticks come without the loop's wait between them (gaps far under one period)."""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Iterator

import pytest

from planners.agent.robotsim import MAX_CATCH_UP_S, RobotSim, RobotSimConfig
from planners.ros2.node import loopback_config_uri

pytestmark = pytest.mark.slow
STALL_AT = 5


@pytest.fixture
def sim(monkeypatch: pytest.MonkeyPatch) -> Iterator[RobotSim]:
    monkeypatch.setenv("CYCLONEDDS_URI", loopback_config_uri())
    s = RobotSim(RobotSimConfig(domain_id=random.SystemRandom().randint(30, 230)))
    try:
        yield s
    finally:
        s.close()


def _catch_up_run(sim: RobotSim, stall_s: float, after: int) -> int:
    """Stall ``stall_s`` in the 5th tick's callback, run ``after`` more ticks; the number of
    back-to-back ticks (gap under half a period) right after the stall."""
    stop = threading.Event()
    times: list[float] = []

    def on_tick() -> None:
        times.append(time.monotonic())
        if sim.ticks == STALL_AT:
            time.sleep(stall_s)
            times.append(time.monotonic())  # the end of the stall
        if sim.ticks >= STALL_AT + after:
            stop.set()

    worker = threading.Thread(target=sim.run, args=(stop,), kwargs={"on_tick": on_tick})
    worker.start()
    worker.join(timeout=300)
    assert not worker.is_alive()
    period = sim.config.dt_s / sim.config.speed
    gaps = [b - a for a, b in zip(times[STALL_AT:], times[STALL_AT + 1:], strict=False)]
    quick = 0
    for g in gaps:
        if g >= period / 2:
            break
        quick += 1
    return quick


def test_missed_ticks_are_caught_up_back_to_back(sim: RobotSim) -> None:
    # 0.6 s missed = 6 ticks of 0.1 s: they follow the stall without the loop's wait (lost
    # ticks, the old loop, would leave the next gap at a full period: 0 quick ones)
    quick = _catch_up_run(sim, 0.6, after=15)
    assert quick >= 4, quick


def test_only_max_catch_up_of_a_long_stall_is_caught_up(sim: RobotSim) -> None:
    period = sim.config.dt_s / sim.config.speed
    quick = _catch_up_run(sim, MAX_CATCH_UP_S + 1.5, after=40)
    bound = round(MAX_CATCH_UP_S / period)  # 20 ticks
    assert 4 <= quick <= bound + 3, (quick, bound)
