"""Error hierarchy of :mod:`planners` (with :mod:`planners.sim` and the planner agent,
:mod:`planners.agent`), under :class:`crowdnav_base.errors.CrowdNavError`.

The agent's HTTP app maps its errors: :class:`RunConflictError` -> 409,
:class:`RunNotFoundError` -> 404, :class:`RequestFieldError` -> 422 naming the field; a bag
that cannot be replayed is a :class:`BagFileError` (``path: what was expected``).
"""

from __future__ import annotations

from pathlib import Path

from crowdnav_base.errors import CrowdNavError

__all__ = [
    "AgentError",
    "BagFileError",
    "ConfigError",
    "CrowdNavError",
    "DataFileError",
    "PerceptionMismatchError",
    "PlannerNotResetError",
    "RequestFieldError",
    "RunConflictError",
    "RunNotFoundError",
    "UnknownPlannerError",
]


class DataFileError(CrowdNavError):
    """A dataset or trial file is missing or malformed.

    The message reads ``path:line: what was expected`` (line omitted when unknown).
    """

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = Path(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else f"{self.path}"
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple[type[DataFileError], tuple[Path, str, int | None]]:
        # a worker process's error pickles back to the parent with its own arguments
        return (type(self), (self.path, self.reason, self.line))


class ConfigError(CrowdNavError, ValueError):
    """A configuration value is out of range or inconsistent."""


class UnknownPlannerError(CrowdNavError, KeyError):
    """A planner name that is not in the registry; the message lists the known names."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class PerceptionMismatchError(CrowdNavError, ValueError):
    """A planner got an observation of a perception it is not run with."""


class PlannerNotResetError(CrowdNavError, RuntimeError):
    """A planner was asked to act before ``reset`` started a trial."""


# --------------------------------------------------------------------------- the planner agent
class AgentError(CrowdNavError):
    """Base of the planner agent's errors."""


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

    def __reduce__(self) -> tuple[type[RequestFieldError], tuple[str, str]]:
        return (type(self), (self.field, str(self)))


class BagFileError(DataFileError):
    """A ROS 2 bag that cannot be replayed (missing, truncated, without a needed topic)."""
