"""The wheel's packages (the rest of the build configuration is in pyproject.toml).

Every package found in the checkout, plus ``templates/`` and ``migrations/`` installed as
``studyapp.templates`` and ``studyapp.migrations`` (``[tool.setuptools.package-dir]``), so the
installed app finds its pages and its Alembic scripts without the checkout.
"""

from setuptools import find_packages, setup

MAPPED = ["studyapp.templates", "studyapp.migrations", "studyapp.migrations.versions"]

setup(packages=find_packages(include=["crowdnav*", "planners*", "studyapp*", "analysis*"])
      + MAPPED)
