"""The errors of :mod:`analysis` (under the project's base :class:`CrowdNavError`)."""

from __future__ import annotations

from crowdnav_base.errors import CrowdNavError

__all__ = ["AnalysisError", "BenchConfigError", "BenchJobError", "CrowdNavError"]


class AnalysisError(CrowdNavError):
    """Base of the analysis package's errors."""


class BenchConfigError(AnalysisError, ValueError):
    """A benchmark grid that cannot run: an unknown name, an empty list, data that is absent."""


class BenchJobError(AnalysisError):
    """A benchmark job raised; the message names the job (finished jobs stay stored)."""
