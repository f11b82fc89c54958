"""Data folders that sit at the top of the repository and inside the package of a wheel.

``templates/`` and ``migrations/`` stay at the top level of the checkout; the wheel maps them to
``studyapp/templates`` and ``studyapp/migrations`` (``[tool.setuptools.package-dir]`` in
``pyproject.toml``). :func:`data_dir` finds a folder in either place.
"""

from __future__ import annotations

from pathlib import Path

from crowdnav_base.errors import CrowdNavError


def data_dir(package_dir: Path, name: str) -> Path:
    """``package_dir / name`` (installed wheel), else ``package_dir.parent / name`` (checkout).

    Raises :class:`CrowdNavError` naming both places when neither is a directory.
    """
    candidates = (package_dir / name, package_dir.parent / name)
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise CrowdNavError(f"data folder {name!r} not found: neither {candidates[0]} nor "
                        f"{candidates[1]} is a directory (a broken installation?)")
