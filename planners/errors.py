"""Error hierarchy of :mod:`planners` (and :mod:`planners.sim`)."""

from __future__ import annotations

from pathlib import Path

from crowdnav.errors import CrowdNavError

__all__ = [
    "ConfigError",
    "CrowdNavError",
    "DataFileError",
    "PerceptionMismatchError",
    "PlannerNotResetError",
    "UnknownPlannerError",
]


class DataFileError(CrowdNavError):
    """A dataset or trial file is missing or malformed.

    The message reads ``path:line: what was expected`` (line omitted when unknown).
    """

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = Path(path)
        self.line = line
        where = f"{self.path}:{line}" if line is not None else f"{self.path}"
        super().__init__(f"{where}: {message}")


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
