"""The benchmark grid's configuration (:class:`BenchConfig`) and its data check."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.errors import BenchConfigError
from planners.registry import get_spec
from planners.types import MODES, PERCEPTIONS, SCENES, TASKS

SYNTHETIC_SCENES: tuple[str, ...] = ("synthetic",)
"""Scenes built into the code (no shared data needed); they have generated trials only."""
ALL_SCENES: tuple[str, ...] = SCENES + SYNTHETIC_SCENES
TRIAL_SOURCES: tuple[str, ...] = ("gmpc", "generated")
EXECUTORS: tuple[str, ...] = ("local", "dask")
"""``local``: this process or a local process pool; ``dask``: a Dask distributed cluster."""
DATA_MODES: tuple[str, ...] = ("scatter", "path")
"""How a cluster's workers get the data: ``scatter`` (sent once by this process) or ``path``
(each worker reads the dataset and checkpoint paths itself)."""

Sweep = tuple[tuple[str, tuple[Any, ...]], ...]
"""``((key, (v1, v2, ...)), ...)``: each key a planner config field (``horizon``) or one planner's
field (``edge-mpc.edge_offset_m``); the grid runs every combination of the values."""


def parse_value(text: str) -> Any:
    """A sweep value: JSON (``1``, ``0.5``, ``true``, ``null``, ``"x"``), else the plain string."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_sweep(text: str) -> tuple[str, tuple[Any, ...]]:
    """``"key=v1,v2,..."`` -> ``(key, (v1, v2, ...))``; BenchConfigError naming what is wrong."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise BenchConfigError(f"--sweep {text!r}: expected key=v1,v2,... "
                               "(e.g. edge-mpc.edge_offset_m=0.5,1.0,1.5)")
    parsed = tuple(parse_value(v.strip()) for v in values.split(","))
    if any(v == "" for v in parsed):
        raise BenchConfigError(f"--sweep {text!r}: an empty value")
    if len({json.dumps(v, sort_keys=True) for v in parsed}) != len(parsed):
        raise BenchConfigError(f"--sweep {text!r}: a value is listed twice")
    return key, parsed

@dataclass(frozen=True)
class BenchConfig:
    """One benchmark grid.

    Attributes
    ----------
    planners : registry names (``planners.registry.PLANNERS``).
    scenes : ETH/UCY scenes (``eth`` ... ``univ``) and/or ``synthetic``.
    tasks : ``flow`` and/or ``cross``.
    modes : ``offline`` (pedestrians replay the data) and/or ``online`` (ORCA pedestrians).
    perceptions : ``perfect`` and/or ``lidar``.
    trials : trial source, ``gmpc`` (the 732 G-MPC trials) or ``generated`` (our generator).
    per_scenario : keep the first N trials of each scene x task in list order (None: all).
    trial_ids : keep only the trials whose ``trial_id`` (the row of the G-MPC list, or of the
        generated list) is listed (None: all).
    time_factor : time limit = factor x straight-line travel time at v_max (paper: 6).
    seed : base seed; each job's seed is derived from ``(seed, scene, trial_id)``.
    workers : worker processes; 1 runs every job in this process (``local``); the number of
        workers of the local Dask cluster started without ``address`` (``dask``).
    sweep : planner config values to run in every combination (:data:`Sweep`); each row stores
        its combination (``sweep`` column, JSON) and the resolved config.
    executor : ``local`` or ``dask`` (:data:`EXECUTORS`).
    address : the Dask scheduler to connect to (``tcp://host:8786``); None starts a local
        cluster of ``workers`` processes.
    retries : how often a job that raised is retried (Dask; a job whose worker was lost is
        rescheduled anyway).
    data : ``scatter`` or ``path`` (:data:`DATA_MODES`, Dask only).
    dataset_root : ETH/UCY root (None: ``planners.paths.dataset_root()``).
    out : output directory (``trials.parquet``, ``rows/``, ``summary.csv``).
    """

    planners: tuple[str, ...]
    scenes: tuple[str, ...] = SCENES
    tasks: tuple[str, ...] = TASKS
    modes: tuple[str, ...] = ("offline",)
    perceptions: tuple[str, ...] = ("perfect",)
    trials: str = "gmpc"
    per_scenario: int | None = None
    trial_ids: tuple[int, ...] | None = None
    time_factor: float = 6.0
    seed: int = 0
    workers: int = 1
    dataset_root: str | None = None
    out: str = "out/bench"
    sweep: Sweep = ()
    executor: str = "local"
    address: str | None = None
    retries: int = 2
    data: str = "scatter"

    def __post_init__(self) -> None:
        for name in ("planners", "scenes", "tasks", "modes", "perceptions"):
            value = getattr(self, name)
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise BenchConfigError(f"{name} must be a sequence of names, got {value!r}")
            object.__setattr__(self, name, tuple(value))
            if not value:
                raise BenchConfigError(f"{name} is empty")
            if len(set(value)) != len(value):
                raise BenchConfigError(f"{name} lists a name twice: {', '.join(value)}")
        for name in self.planners:
            get_spec(name)  # raises UnknownPlannerError listing the known names
        _check_names("scene", self.scenes, ALL_SCENES)
        _check_names("task", self.tasks, TASKS)
        _check_names("mode", self.modes, MODES)
        _check_names("perception", self.perceptions, PERCEPTIONS)
        _check_names("trial source", (self.trials,), TRIAL_SOURCES)
        if self.trials == "gmpc":
            synthetic = [s for s in self.scenes if s in SYNTHETIC_SCENES]
            if synthetic:
                raise BenchConfigError(
                    f"scene {synthetic[0]!r} has no G-MPC trials; use --trials generated"
                )
        if self.per_scenario is not None and self.per_scenario < 1:
            raise BenchConfigError(f"per_scenario must be >= 1, got {self.per_scenario}")
        if self.trial_ids is not None:
            object.__setattr__(self, "trial_ids", tuple(int(i) for i in self.trial_ids))
            if not self.trial_ids:
                raise BenchConfigError("trial_ids is empty")
        if not (math.isfinite(self.time_factor) and self.time_factor > 0):
            raise BenchConfigError(f"time_factor must be > 0, got {self.time_factor}")
        if self.workers < 1:
            raise BenchConfigError(f"workers must be >= 1, got {self.workers}")
        _check_names("executor", (self.executor,), EXECUTORS)
        _check_names("data mode", (self.data,), DATA_MODES)
        if self.address is not None and self.executor != "dask":
            raise BenchConfigError("--address needs --executor dask")
        if self.retries < 0:
            raise BenchConfigError(f"retries must be >= 0, got {self.retries}")
        sweep = tuple((str(k), tuple(v)) for k, v in self.sweep)
        keys = [k for k, _ in sweep]
        if len(set(keys)) != len(keys):
            raise BenchConfigError(f"--sweep lists a key twice: {', '.join(keys)}")
        if any(not v for _, v in sweep):
            raise BenchConfigError("--sweep: a key without values")
        object.__setattr__(self, "sweep", sweep)

    @property
    def out_dir(self) -> Path:
        return Path(self.out)


def _check_names(what: str, names: Iterable[str], known: Sequence[str]) -> None:
    for name in names:
        if name not in known:
            raise BenchConfigError(f"unknown {what} {name!r}; known: {', '.join(known)}")




def check_data(config: BenchConfig) -> None:
    """Fail early, in one line, when real scenes are asked for and the data is not there."""
    from planners.paths import ENV_BENCHMARKS, ENV_DATASET, benchmarks_root, dataset_root

    real = [s for s in config.scenes if s in SCENES]
    if not real:
        return
    root = dataset_root(config.dataset_root)
    if root is None or not root.is_dir():
        where = f" ({root} does not exist)" if root is not None else ""
        raise BenchConfigError(
            f"scene {real[0]} needs the ETH/UCY data{where}: put it at ../shared/datasets/eth_ucy "
            f"(see the README), set {ENV_DATASET} or pass --dataset-root; "
            "or run --scenes synthetic --trials generated"
        )
    if config.trials == "gmpc" and benchmarks_root() is None:
        raise BenchConfigError(
            "the G-MPC trial list is missing: put gmpc_v1_trials.csv in ../shared/benchmarks "
            f"(see the README) or set {ENV_BENCHMARKS}; or use --trials generated"
        )


