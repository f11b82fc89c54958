"""The built wheel runs outside the checkout: ``crowdnav db upgrade`` and ``crowdnav serve``.

Builds the wheel (``pip wheel --no-deps``), makes a fresh venv in a temporary folder and gives
it the project venv's dependencies through a ``.pth`` file naming the project venv's
site-packages (``.pth`` files inside a folder named that way are not processed, so the
editable install's finder, which maps the packages to this checkout, does not come along),
installs the wheel there with ``--no-deps`` and, from a temporary working directory:
migrates a SQLite file, serves the app on a free 127.0.0.1 port and fetches the login page
(rendered from the packaged ``templates/``) and a static CSS file.
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import sysconfig
import time
import urllib.request
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.servers import free_port

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("crowdnav", "crowdnav_base", "planners", "studyapp", "analysis")

pytestmark = pytest.mark.slow


def _run(cmd: list[str], *, cwd: Path, env: dict[str, str],
         timeout: float = 300) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    assert proc.returncode == 0, f"{cmd}: rc {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


def _get(url: str) -> tuple[int, str, bytes]:
    with urllib.request.urlopen(url, timeout=10) as resp:
        return resp.status, resp.headers.get("content-type", ""), resp.read()


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path, dict]]:
    """(venv, working dir outside the repo, environment) with the wheel installed."""
    root = tmp_path_factory.mktemp("wheel")
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV") and not k.startswith("CROWDNAV_")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    dist = root / "dist"
    # pip builds in the checkout's build/ folder: two xdist workers building at once would race
    # there, so the build holds a lock (a file beside the workers' shared temp root)
    with (tmp_path_factory.getbasetemp().parent / "crowdnav-wheel.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist),
              str(REPO)], cwd=root, env=env)
    (wheel,) = dist.glob("crowdnav_study-*.whl")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=root, env=env)
    python = venv / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                      "['purelib'])"], cwd=root, env=env).stdout.strip())
    (site / "project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
          str(wheel)], cwd=root, env=env)
    (root / "wheel.txt").write_text("\n".join(zipfile.ZipFile(wheel).namelist()))
    work = root / "work"
    work.mkdir()
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    yield venv, work, env


def test_packages_come_from_the_new_venv(installed: tuple[Path, Path, dict]) -> None:
    venv, work, env = installed
    probe = ("import json, sys; import " + ", ".join(PACKAGES) + "; "
             "print(json.dumps({'files': {m: sys.modules[m].__file__ for m in "
             f"{PACKAGES!r}}}, 'editable': [m for m in sys.modules if 'editable' in m], "
             "'finders': [type(f).__name__ for f in sys.meta_path]}))")
    got = json.loads(_run([str(venv / "bin" / "python"), "-c", probe], cwd=work,
                          env=env).stdout)
    for name, file in got["files"].items():
        assert Path(file).is_relative_to(venv), f"{name} imported from {file}"
        assert not Path(file).is_relative_to(REPO), f"{name} imported from the checkout"
    assert got["editable"] == [], "the editable install's finder leaked into the new venv"
    assert not any("Editable" in f for f in got["finders"]), got["finders"]


def test_db_upgrade_and_serve_from_the_wheel(installed: tuple[Path, Path, dict]) -> None:
    venv, work, env = installed
    crowdnav = str(venv / "bin" / "crowdnav")
    url = f"sqlite:///{work / 'study.sqlite'}"
    out = _run([crowdnav, "db", "upgrade", "--db", url], cwd=work, env=env).stdout
    assert "revision (none)" not in out and "(head " in out
    current = _run([crowdnav, "db", "current", "--db", url], cwd=work, env=env).stdout
    revision, head = current.rsplit("revision ", 1)[1].split(" (head ")
    assert revision == head.rstrip(")\n") and revision != "(none)"

    port = free_port()
    env = {**env, "CROWDNAV_SECRET_KEY": "packaging-test-secret-key-0123456789"}
    server = subprocess.Popen([crowdnav, "serve", "--db", url, "--port", str(port),
                               "--log-level", "warning"], cwd=work, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 300  # a hang guard (imports on a loaded machine)
        while True:
            assert server.poll() is None, server.communicate()[0]
            try:
                status, ctype, body = _get(f"{base}/login")
                break
            except OSError:
                assert time.monotonic() < deadline, "the server did not answer within 300 s"
                time.sleep(0.2)
        assert status == 200 and ctype.startswith("text/html")
        page = body.decode()
        assert "<h1>Experimenter login</h1>" in page  # templates/login.html
        assert '<link rel="stylesheet" href="/static/app.css">' in page  # templates/base.html
        status, ctype, css = _get(f"{base}/static/app.css")
        assert status == 200 and ctype.startswith("text/css")
        assert css == (REPO / "studyapp" / "static" / "app.css").read_bytes()
    finally:
        server.terminate()
        server.wait(timeout=20)


# the folders of data files the installed app reads, and where the wheel puts them
DATA_FOLDERS = {"templates": "studyapp/templates", "migrations": "studyapp/migrations",
                "studyapp/static": "studyapp/static"}


def test_the_wheel_ships_every_template_migration_and_static_file(
        installed: tuple[Path, Path, dict]) -> None:
    venv, _, _ = installed
    names = set((venv.parent / "wheel.txt").read_text().splitlines())
    for folder, target in DATA_FOLDERS.items():
        files = [p.relative_to(REPO / folder) for p in (REPO / folder).rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts]
        assert files, folder
        missing = [str(f) for f in files if f"{target}/{f.as_posix()}" not in names]
        assert missing == [], f"{folder}: not in the wheel: {missing}"


def test_the_wheel_ships_the_planners_weights_and_the_report_templates(
        installed: tuple[Path, Path, dict]) -> None:
    """Every committed model the planners load (``planners/checkpoints/*.pt`` with their
    records) and the report's templates; not the training states kept to resume a training."""
    venv, _, _ = installed
    names = set((venv.parent / "wheel.txt").read_text().splitlines())
    weights = sorted(p.name for p in (REPO / "planners" / "checkpoints").glob("*.pt"))
    assert "crowdattn_rl.pt" in weights and "group_conv_eth.pt" in weights
    missing = [w for w in weights if f"planners/checkpoints/{w}" not in names]
    assert missing == []
    templates = [p.name for p in (REPO / "analysis" / "report" / "templates").iterdir()]
    assert templates and all(f"analysis/report/templates/{t}" in names for t in templates)
    assert not any(n.startswith("planners/checkpoints/training/") for n in names)
