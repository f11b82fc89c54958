"""The project's one error base class; each package's ``errors`` module derives from it."""

from __future__ import annotations


class CrowdNavError(Exception):
    """Base of every error raised by crowdnav-study (planners, simulator, study app, analysis)."""
