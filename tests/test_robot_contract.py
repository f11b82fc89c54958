"""The robot link's vocabulary is one on both sides: every event kind and run state the agent
sends is one the app accepts (a kind the app does not know is a 422 and parks the run's
telemetry: the run would stay "running" in the console)."""

from typing import get_args

from planners.agent.runner import RunState as AgentRunState
from planners.agent.telemetry import EVENT_KINDS
from studyapp.models.robot import TERMINAL_EVENTS, EventKind
from studyapp.models.robot import RunState as AppRunState


def test_every_agent_event_kind_is_accepted_by_the_app() -> None:
    missing = set(EVENT_KINDS) - set(get_args(EventKind))
    assert not missing, f"the app refuses agent event kinds {sorted(missing)}"


def test_every_agent_run_state_is_an_app_run_state() -> None:
    app = {s.value for s in AppRunState}
    assert {s.value for s in AgentRunState} <= app


def test_every_terminal_agent_state_has_an_event_that_settles_it() -> None:
    settled = {s.value for s in TERMINAL_EVENTS.values()}
    ended = {s.value for s in AgentRunState if not s.live}
    # the agent's terminal states, each reached through one terminal event kind
    assert ended <= settled
    assert set(TERMINAL_EVENTS) <= set(EVENT_KINDS)
