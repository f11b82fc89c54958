"""The wheel's packages (the rest of the build configuration is in pyproject.toml).

Every package found in the checkout, plus ``templates/`` and ``migrations/`` installed as
``studyapp.templates`` and ``studyapp.migrations`` (``[tool.setuptools.package-dir]``), so the
installed app finds its pages and its Alembic scripts without the checkout. The folders that
hold only data (the templates' subfolders, ``studyapp/static``, ``analysis/report/templates``,
``planners/checkpoints``: the committed weights the planners load) are listed as packages too,
as setuptools asks of every folder that ships files.
"""

from setuptools import find_namespace_packages, find_packages, setup

MAPPED = ["studyapp.templates", "studyapp.migrations", "studyapp.migrations.versions"]
DATA = ([f"studyapp.templates.{p}" for p in find_namespace_packages(where="templates")]
        + [f"studyapp.{p}" for p in find_namespace_packages(where="studyapp", include=["static*"])]
        + [f"analysis.{p}" for p in find_namespace_packages(where="analysis",
                                                             include=["report.templates*"])]
        + [f"planners.{p}" for p in find_namespace_packages(where="planners",
                                                             include=["checkpoints"])])

setup(packages=find_packages(include=["crowdnav*", "planners*", "studyapp*", "analysis*"])
      + MAPPED + DATA)
