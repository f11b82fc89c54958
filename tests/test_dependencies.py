"""The dependencies in ``pyproject.toml`` are the ones the code imports.

Every ``import`` of the package modules (``crowdnav/``, ``crowdnav_base/``, ``planners/``,
``studyapp/``, ``analysis/``; function-level imports included, found with :mod:`ast`) that is
neither the standard library nor the project itself must come from a distribution in
``[project] dependencies`` (import names mapped to distributions by
:func:`importlib.metadata.packages_distributions`, so ``sklearn`` is ``scikit-learn``); every
declared dependency must be imported, or be on :data:`USED_WITHOUT_IMPORT` with the module that
imports it for us (checked too). The tests' imports likewise come from the dependencies or the
``dev`` extra, whose entries are imported by the tests or are tools the test command runs.
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata as md
import re
import sys
import tomllib
from functools import cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("crowdnav", "crowdnav_base", "planners", "studyapp", "analysis")
FIRST_PARTY = {*PACKAGES, "tests"}

#: declared, never imported by our code: the library module that imports it
USED_WITHOUT_IMPORT = {
    "itsdangerous": "starlette.middleware.sessions",  # signs the login cookie
    "python-multipart": "starlette.formparsers",  # parses the console's forms and uploads
}
#: dev entries that are tools rather than imports: the text that runs them in scripts/test
DEV_TOOLS = {
    "ruff": "ruff check",
    "mypy": "mypy",
    "import-linter": "lint-imports",
    "pytest-xdist": "pytest -n",
}
#: dev entries imported by a library the tests use: that library's module
DEV_USED_WITHOUT_IMPORT = {
    "httpx2": "starlette.testclient",  # starlette's TestClient prefers it over httpx
}


def _norm(name: str) -> str:
    """A distribution name normalised (PEP 503): ``Jinja2`` and ``jinja2`` are one."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(spec: str) -> str:
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", spec)
    assert m, f"pyproject.toml: cannot read the requirement {spec!r}"
    return _norm(m.group(1))


@cache
def _project() -> dict[str, object]:
    with (REPO / "pyproject.toml").open("rb") as f:
        project: dict[str, object] = tomllib.load(f)["project"]
    return project


def _declared() -> set[str]:
    deps = _project()["dependencies"]
    assert isinstance(deps, list)
    return {_requirement_name(d) for d in deps}


def _declared_dev() -> set[str]:
    extras = _project()["optional-dependencies"]
    assert isinstance(extras, dict)
    return {_requirement_name(d) for d in extras["dev"]}


def imported_modules(folders: list[Path]) -> dict[str, set[str]]:
    """Top-level names of every absolute import under ``folders`` (module level or inside
    functions, ``TYPE_CHECKING`` blocks included) that are neither stdlib nor first party ->
    the files (``path:line``) importing them."""
    found: dict[str, set[str]] = {}
    for folder in folders:
        for path in sorted(folder.rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top in sys.stdlib_module_names or top in FIRST_PARTY:
                        continue
                    where = path.relative_to(REPO) if path.is_relative_to(REPO) else path
                    found.setdefault(top, set()).add(f"{where}:{node.lineno}")
    return found


def _distributions(modules: dict[str, set[str]]) -> tuple[dict[str, set[str]], list[str]]:
    """Distribution -> where it is imported, and the modules no installed distribution has."""
    owners = md.packages_distributions()
    dists: dict[str, set[str]] = {}
    unknown = []
    for module, where in sorted(modules.items()):
        names = owners.get(module)
        if not names:
            unknown.append(f"{module} (imported at {sorted(where)[0]})")
            continue
        for name in names:
            dists.setdefault(_norm(name), set()).update(where)
    return dists, unknown


def _imports_it(library_module: str, dist: str) -> bool:
    """Whether importing ``library_module`` loads a top-level module of ``dist``."""
    importlib.import_module(library_module)
    tops = {m for m, ds in md.packages_distributions().items() if dist in map(_norm, ds)}
    return bool(tops & set(sys.modules))


def test_package_imports_are_declared_and_declared_ones_imported() -> None:
    modules = imported_modules([REPO / p for p in PACKAGES])
    dists, unknown = _distributions(modules)
    assert unknown == [], f"imported, but no installed distribution provides it: {unknown}"
    declared = _declared()
    undeclared = {d: sorted(w)[:3] for d, w in dists.items() if d not in declared}
    assert undeclared == {}, f"imported but not in [project] dependencies: {undeclared}"
    unused = sorted(declared - set(dists) - set(USED_WITHOUT_IMPORT))
    assert unused == [], f"declared but never imported (drop, or explain in " \
                         f"USED_WITHOUT_IMPORT): {unused}"
    for dist, library in USED_WITHOUT_IMPORT.items():
        assert dist in declared and dist not in dists, dist  # the list stays minimal
        assert _imports_it(library, dist), f"{library} does not import {dist}"


def test_test_imports_are_declared_and_dev_entries_used() -> None:
    modules = imported_modules([REPO / "tests"])
    dists, unknown = _distributions(modules)
    assert unknown == [], f"tests import what no installed distribution provides: {unknown}"
    declared, dev = _declared(), _declared_dev()
    undeclared = {d: sorted(w)[:3] for d, w in dists.items() if d not in declared | dev}
    assert undeclared == {}, f"the tests import these, declared nowhere: {undeclared}"
    script = (REPO / "scripts" / "test").read_text(encoding="utf-8")
    for dist in sorted(dev - set(dists)):
        if dist in DEV_TOOLS:
            assert DEV_TOOLS[dist] in script, f"{dist}: scripts/test does not run it"
        elif dist in DEV_USED_WITHOUT_IMPORT:
            assert _imports_it(DEV_USED_WITHOUT_IMPORT[dist], dist), dist
        else:
            pytest.fail(f"dev dependency {dist} is neither imported by the tests nor a tool")


def test_the_scan_sees_function_level_imports(tmp_path: Path) -> None:
    """The check could fail: a function-level import and a ``from`` import are found, a
    relative one and the stdlib are not."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "m.py").write_text("import os\nfrom . import sibling\n\n"
                              "def f():\n    import dask.array\n    from yaml import safe_load\n")
    found = imported_modules([pkg])
    assert set(found) == {"dask", "yaml"}
    assert {w.rsplit(":", 1)[1] for w in found["dask"]} == {"5"}
