"""Errors of the planner agent, under :class:`crowdnav.errors.CrowdNavError`.

The HTTP app maps them: :class:`RunConflictError` -> 409, :class:`RunNotFoundError` -> 404,
:class:`RequestFieldError` -> 422 naming the field. A bad bag file is a
:class:`planners.errors.DataFileError` (``path: what was expected``).
"""

from __future__ import annotations

from planners.errors import CrowdNavError, DataFileError

__all__ = ["AgentError", "BagFileError", "RequestFieldError", "RunConflictError",
           "RunNotFoundError"]


class AgentError(CrowdNavError):
    """Base of the agent's errors."""


class RunConflictError(AgentError):
    """The request conflicts with the agent's state (a live run, a latched e-stop, ...)."""


class RunNotFoundError(AgentError, KeyError):
    """No run with that id."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class RequestFieldError(AgentError, ValueError):
    """A run request field the agent cannot honour; ``field`` names it (``planner``, ...)."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(message)


class BagFileError(DataFileError):
    """A ROS 2 bag that cannot be replayed (missing, truncated, without a needed topic)."""
