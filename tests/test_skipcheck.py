"""The no-skips check (:mod:`tests.skipcheck`) on a tiny suite run in a real pytest process."""

from __future__ import annotations

import glob
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.skipcheck import ENV_ALLOWED, ENV_FLAG, read_allowed

REPO = Path(__file__).resolve().parents[1]

TINY_SUITE = {
    "test_a.py": '''
import pytest

def test_runs():
    assert True

@pytest.mark.skipif(True, reason="capability absent")
def test_marked():
    pass

@pytest.mark.parametrize("n", [1, 2])
def test_skips_inside(n):
    if n == 2:
        pytest.skip("two is skipped")

@pytest.mark.xfail(reason="known bug", strict=True)
def test_xfail():
    assert False

@pytest.mark.xfail(reason="flaky")
def test_xpass():
    assert True

def test_xfail_called():
    pytest.xfail("not done yet")
''',
    "test_b.py": '''
import pytest

pytest.skip("whole module", allow_module_level=True)

def test_never():
    pass
''',
}
SKIPPED = ("test_a.py::test_marked", "test_a.py::test_skips_inside[2]", "test_b.py")
#: xfail-marked or xfail-called tests, which the rule counts like skips
XFAILED = ("test_a.py::test_xfail", "test_a.py::test_xpass", "test_a.py::test_xfail_called")


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    for name, text in TINY_SUITE.items():
        (tmp_path / name).write_text(text)
    return tmp_path


def _run(suite: Path, *args: str, flag: bool = True,
         allowed: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in (ENV_FLAG, ENV_ALLOWED)}
    env["PYTHONPATH"] = str(REPO)
    if flag:
        env[ENV_FLAG] = "1"
    if allowed is not None:
        env[ENV_ALLOWED] = str(allowed)
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "tests.skipcheck", "-p", "no:cacheprovider",
         "-q", *args, str(suite)],
        cwd=suite, env=env, capture_output=True, text=True, timeout=600, check=False,  # hang guard
    )


def _reported(stdout: str) -> set[str]:
    """Node ids on the check's ``SKIPPED|XFAIL|XPASS <node id>: <reason>`` lines (the tiny
    suite runs without -r, so pytest itself prints none of these)."""
    return {line.split(" ", 1)[1].split(": ", 1)[0] for line in stdout.splitlines()
            if line.startswith(("SKIPPED ", "XFAIL ", "XPASS "))}


@pytest.mark.parametrize("xdist", [False, True], ids=["serial", "xdist-2"])
def test_unexpected_skips_fail_the_session_and_are_named(tiny: Path, xdist: bool) -> None:
    proc = _run(tiny, *(["-n", "2"] if xdist else []))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert _reported(proc.stdout) == set(SKIPPED) | set(XFAILED)
    assert "SKIPPED test_a.py::test_marked: capability absent" in proc.stdout
    assert "SKIPPED test_b.py: whole module" in proc.stdout
    assert "6 unexpected skip(s) or xfail(s)" in proc.stdout


@pytest.mark.parametrize("xdist", [False, True], ids=["serial", "xdist-2"])
def test_xfails_fail_the_session_like_skips(tiny: Path, xdist: bool) -> None:
    """An xfail (marked, called, or a non-strict one that passed) fails the rule unless
    listed; a strict xfail that passed is an ordinary failure, not counted twice."""
    allowed = tiny / "allowed.txt"
    allowed.write_text("".join(f"{glob.escape(s)}\n" for s in SKIPPED))  # every skip allowed
    proc = _run(tiny, *(["-n", "2"] if xdist else []), allowed=allowed)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert _reported(proc.stdout) == set(XFAILED)
    assert "XFAIL test_a.py::test_xfail: known bug" in proc.stdout
    assert "XPASS test_a.py::test_xpass: flaky" in proc.stdout
    assert "XFAIL test_a.py::test_xfail_called: not done yet" in proc.stdout
    assert "3 unexpected skip(s) or xfail(s)" in proc.stdout
    # listed, they pass the rule
    allowed.write_text("".join(f"{glob.escape(s)}\n" for s in SKIPPED + XFAILED))
    assert _run(tiny, allowed=allowed).returncode == 0
    # a strict xfail that passes is a failure of its own, not one of the rule's
    (tiny / "test_c.py").write_text(
        "import pytest\n\n@pytest.mark.xfail(reason='fixed', strict=True)\n"
        "def test_strict_xpass():\n    assert True\n")
    proc = _run(tiny, allowed=allowed)
    assert proc.returncode == 1 and "1 failed" in proc.stdout, proc.stdout
    assert _reported(proc.stdout) == set()


def test_allowed_skips_pass_and_the_flag_is_needed(tiny: Path) -> None:
    allowed = tiny / "allowed.txt"
    allowed.write_text("# comment line\ntest_a.py::test_marked  # absent on purpose\n"
                       "test_a.py::test_skips_inside[[]2]\n\ntest_b.py\ntest_a.py::test_x*\n")
    assert read_allowed(allowed) == ("test_a.py::test_marked", "test_a.py::test_skips_inside[[]2]",
                                     "test_b.py", "test_a.py::test_x*")
    assert _run(tiny, allowed=allowed).returncode == 0
    allowed.write_text("test_a.py::*\n")  # a pattern: test_b.py is still not allowed
    proc = _run(tiny, allowed=allowed)
    assert proc.returncode == 1 and _reported(proc.stdout) == {"test_b.py"}
    assert _run(tiny, flag=False).returncode == 0


def test_a_real_failure_keeps_its_exit_status(tiny: Path) -> None:
    (tiny / "test_c.py").write_text("def test_fails():\n    assert 1 == 2\n")
    proc = _run(tiny)
    assert proc.returncode == 1 and "1 failed" in proc.stdout
    assert "6 unexpected skip(s) or xfail(s)" in proc.stdout


def test_repository_allows_no_skips_today() -> None:
    assert read_allowed(REPO / "tests" / "allowed_skips.txt") == ()
