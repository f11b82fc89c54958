"""An interrupt (SIGTERM as KeyboardInterrupt: the matching worker, the demo) can land between
two steps of :meth:`Agent.start_run`: the run's threads made but not yet started. The agent's
clean-up must then still work: ``wait`` and ``shutdown`` on such an agent return instead of
raising ``cannot join thread before it is started`` (which once turned a cancelled matching
job into a failed one)."""

from __future__ import annotations

import threading

from planners.agent.backends.sim import SimBackend
from planners.agent.runner import Agent
from planners.agent.spool import TelemetrySpool


def test_wait_and_shutdown_with_threads_made_but_not_started(agent_settings) -> None:
    settings = agent_settings(realtime=False)
    spool = TelemetrySpool(settings.spool_path)
    agent = Agent(settings, SimBackend(), spool)
    try:
        # the state an interrupt right after the two Thread(...) lines of start_run leaves
        agent._thread = threading.Thread(target=lambda: None)
        agent._watchdog = threading.Thread(target=lambda: None)
        assert agent.wait(timeout_s=0.1) is True
        agent.shutdown()
        # the loop started, the safety thread not yet: the loop is joined, the other skipped
        loop = threading.Thread(target=lambda: None)
        loop.start()
        agent._thread = loop
        assert agent.wait(timeout_s=5.0) is True
    finally:
        spool.close()
