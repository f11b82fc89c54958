"""The Dask worker plugin that ships files to every worker (imported only with Dask)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin


class ShippedFiles(WorkerPlugin):
    """Writes ``files`` (environment variable -> relative path -> bytes) into one worker-local
    temporary folder per variable and sets the variable to it, in the worker's process.

    The scheduler keeps the plugin and runs :meth:`setup` on every worker that joins later or
    is restarted, so each gets the files once.
    """

    def __init__(self, files: Mapping[str, Mapping[str, bytes]]) -> None:
        self.files = {env: dict(tree) for env, tree in files.items()}
        self._dirs: list[str] = []

    def setup(self, worker: object) -> None:
        for env, tree in self.files.items():
            folder = tempfile.mkdtemp(prefix="crowdnav-shipped-")
            self._dirs.append(folder)
            for rel, blob in tree.items():
                path = Path(folder, rel)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(blob)
            os.environ[env] = folder

    def teardown(self, worker: object) -> None:
        for folder in self._dirs:
            shutil.rmtree(folder, ignore_errors=True)


class ShippedTracks(WorkerPlugin):
    """Carries one scene's pedestrian tracks to every worker (``--data scatter``).

    The tracks live in the plugin object the worker keeps (``worker.plugins[name].tracks``),
    so the tasks that replay them take no Dask dependency: a task without dependencies is
    queued on the scheduler and handed to whichever worker has a free thread, while a task
    that depends on scattered data is assigned to a worker when it is submitted and stays
    there (``docs/scale-out.md``). Like :class:`ShippedFiles`, a worker that joins later or is
    restarted gets the tracks too.
    """

    def __init__(self, tracks: object) -> None:
        self.tracks = tracks

    def teardown(self, worker: object) -> None:
        self.tracks = None
