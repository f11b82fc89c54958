"""The grid as jobs: trial loading and selection, per-job seeds and keys, the code version."""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import itertools
import json
import subprocess
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.bench.config import BenchConfig, Sweep
from analysis.errors import BenchConfigError
from planners.errors import ConfigError
from planners.registry import PLANNERS, get_spec
from planners.types import BenchmarkTrial


@dataclass(frozen=True)
class Job:
    """One episode to run: a planner in one setting on one trial.

    ``overrides`` are the planner config entries of a sweep combination (``(field, value)``
    pairs, sorted by field; empty without a sweep); ``config_json`` already includes them.
    """

    planner: str
    mode: str
    perception: str
    trial: BenchmarkTrial
    time_factor: float
    base_seed: int
    seed: int
    config_json: str
    dataset_root: str | None = None
    code_version: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()

    def describe(self) -> str:
        """The job in words, for error messages (``edge-mpc offline/perfect on eth flow trial 3``,
        plus the sweep combination if any)."""
        t = self.trial
        combo = "".join(f" {k}={v!r}" for k, v in self.overrides)
        return f"{self.planner}{combo} {self.mode}/{self.perception} on {t.scene} {t.task} " \
               f"trial {t.trial_id}"

    @property
    def sweep_json(self) -> str:
        """The sweep combination as sorted JSON (``{}`` without a sweep)."""
        return json.dumps(dict(self.overrides), sort_keys=True, default=_json_default)

    @property
    def key(self) -> str:
        """Stable id of the result (the part file's name); the code version is not in it."""
        t = self.trial
        ident = {
            "planner": self.planner,
            "config": self.config_json,
            "mode": self.mode,
            "perception": self.perception,
            "source": t.source,
            "scene": t.scene,
            "task": t.task,
            "trial_id": t.trial_id,
            "start_frame": t.start_frame,
            "start_m": list(t.start_m),
            "goal_m": list(t.goal_m),
            "time_limit_steps": t.time_limit_steps,
            "time_factor": self.time_factor,
            "seed": self.base_seed,
        }
        blob = json.dumps(ident, sort_keys=True).encode()
        return hashlib.sha1(blob).hexdigest()[:20]


# --------------------------------------------------------------------------- trial selection


def job_seed(seed: int, scene: str, trial_id: int) -> int:
    """The per-job seed: a function of ``(seed, scene, trial_id)`` only (32-bit)."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(scene.encode()), int(trial_id)])
    return int(ss.generate_state(1)[0])


def load_trials(config: BenchConfig) -> list[BenchmarkTrial]:
    """The trials of ``config.scenes`` from ``config.trials``, in list order (scene by scene)."""
    from planners.sim.trials import trials_for

    out: list[BenchmarkTrial] = []
    for scene in config.scenes:
        out.extend(
            trials_for(
                scene,
                config.trials,
                root=config.dataset_root,
                time_factor=config.time_factor,
                seed=config.seed,
            )
        )
    return out


def select_trials(
    trials: Sequence[BenchmarkTrial],
    *,
    scenes: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
    per_scenario: int | None = None,
    trial_ids: Sequence[int] | None = None,
) -> list[BenchmarkTrial]:
    """Filter ``trials`` keeping their order.

    ``trial_ids`` keeps the listed ``trial_id`` values (an id not in ``trials`` raises
    BenchConfigError); then scenes and tasks filter; then ``per_scenario`` keeps the first N of each
    scene x task.
    """
    selected = list(trials)
    if trial_ids is not None:
        known = {t.trial_id for t in selected}
        missing = sorted(set(trial_ids) - known)
        if missing:
            lo, hi = (min(known), max(known)) if known else (0, -1)
            raise BenchConfigError(
                f"trial ids not in the trial list: {', '.join(map(str, missing))} "
                f"(the list has ids {lo}..{hi})"
            )
        wanted = set(trial_ids)
        selected = [t for t in selected if t.trial_id in wanted]
    if scenes is not None:
        selected = [t for t in selected if t.scene in scenes]
    if tasks is not None:
        selected = [t for t in selected if t.task in tasks]
    if per_scenario is not None:
        counts: dict[tuple[str, str], int] = {}
        kept: list[BenchmarkTrial] = []
        for t in selected:
            k = (t.scene, t.task)
            if counts.get(k, 0) < per_scenario:
                counts[k] = counts.get(k, 0) + 1
                kept.append(t)
        selected = kept
    return selected


def planner_config_json(name: str, overrides: Mapping[str, Any] | None = None) -> str:
    """The planner's resolved configuration (``PlannerSpec.describe()`` of the spec with
    ``overrides``) as sorted JSON."""
    spec = get_spec(name).with_overrides(**dict(overrides or {}))
    return json.dumps(spec.describe(), sort_keys=True, default=_json_default)


def sweep_combinations(name: str, sweep: Sweep) -> list[tuple[tuple[str, Any], ...]]:
    """The override combinations of planner ``name`` for ``sweep``, in value order.

    A key ``field`` applies to every planner whose config takes it, ``planner.field`` to that
    planner only. Each combination is built once here, so a field the planner does not take or a
    value its config refuses is a BenchConfigError naming the key before anything runs. Returns
    ``[()]`` when no key applies.
    """
    keys: list[tuple[str, str, tuple[Any, ...]]] = []  # (sweep key, field, values)
    for key, values in sweep:
        target, dot, field = key.partition(".")
        if dot and target in PLANNERS:
            if target == name:
                keys.append((key, field, values))
        elif _takes(name, key, values[0]):
            keys.append((key, key, values))
    combos: list[tuple[tuple[str, Any], ...]] = []
    for values in itertools.product(*(v for _, _, v in keys)):
        combo = tuple(sorted(zip((f for _, f, _ in keys), values, strict=True)))
        _check_build(name, combo, keys)
        combos.append(combo)
    return combos


def _build_error(name: str, overrides: Mapping[str, Any]) -> Exception | None:
    spec = get_spec(name).with_overrides(**overrides)
    try:
        spec.build(spec)
    except (TypeError, ValueError, ConfigError) as exc:
        return exc
    return None


def _takes(name: str, field: str, value: Any) -> bool:
    """Whether planner ``name`` takes config ``field`` (a TypeError: an unknown keyword)."""
    return not isinstance(_build_error(name, {field: value}), TypeError)


def _check_build(name: str, combo: tuple[tuple[str, Any], ...],
                 keys: Sequence[tuple[str, str, tuple[Any, ...]]]) -> None:
    exc = _build_error(name, dict(combo))
    if exc is not None:
        named = ", ".join(k for k, _, _ in keys)
        raise BenchConfigError(f"--sweep {named}: planner {name} refuses {dict(combo)}: "
                               f"{type(exc).__name__}: {exc}") from exc


def _json_default(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set, frozenset)):
        return list(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    return repr(value)


def expand_jobs(
    config: BenchConfig, trials: Sequence[BenchmarkTrial], *, code_version: str = ""
) -> tuple[list[Job], list[str]]:
    """The grid as jobs (planner x sweep combination x mode x perception x trial, in that
    nesting order; see :func:`sweep_combinations`).

    ``trials`` must already be selected (:func:`select_trials`). Returns ``(jobs, excluded)``;
    ``excluded`` names each planner/perception pair left out because the planner's spec does not
    list that perception (e.g. ``"ped-linear/lidar"``).
    """
    jobs: list[Job] = []
    excluded: list[str] = []
    for name in config.planners:
        spec = PLANNERS[name]
        kept = [p for p in config.perceptions if p in spec.perceptions]
        excluded.extend(f"{name}/{p}" for p in config.perceptions if p not in kept)
        combos = sweep_combinations(name, config.sweep) if config.sweep and kept else [()]
        for combo in combos:
            cfg = planner_config_json(name, dict(combo))
            for perception, mode, t in itertools.product(kept, config.modes, trials):
                jobs.append(
                    Job(
                        planner=name,
                        mode=mode,
                        perception=perception,
                        trial=t,
                        time_factor=config.time_factor,
                        base_seed=config.seed,
                        seed=job_seed(config.seed, t.scene, t.trial_id),
                        config_json=cfg,
                        dataset_root=config.dataset_root,
                        code_version=code_version,
                        overrides=combo,
                    )
                )
    _check_sweep_applies(config, {k for j in jobs for k, _ in j.overrides})
    return jobs, excluded


def _check_sweep_applies(config: BenchConfig, used: set[str]) -> None:
    """Every sweep key names a planner of the grid and a field some planner takes."""
    for key, _ in config.sweep:
        target, dot, field = key.partition(".")
        if dot and target in PLANNERS:
            if target not in config.planners:
                raise BenchConfigError(f"--sweep {key}: planner {target} is not in --planners")
            if field not in used:
                raise BenchConfigError(f"--sweep {key}: planner {target} does not take {field}")
        elif key not in used:
            raise BenchConfigError(f"--sweep {key}: no planner of {', '.join(config.planners)} "
                                   "takes it")


def code_version() -> str:
    """``git describe --always --dirty --tags`` of the repository, else the package version."""
    from planners.paths import repo_root

    try:
        proc = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=repo_root(),
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        if proc.returncode == 0 and proc.stdout.strip():
            return proc.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        from importlib.metadata import version

        return f"crowdnav-study {version('crowdnav-study')}"
    except Exception:
        return "unknown"


def plan_jobs(config: BenchConfig) -> tuple[list[Job], list[str]]:
    """Load and select the trials of ``config`` and expand the grid (see :func:`expand_jobs`)."""
    trials = select_trials(
        load_trials(config),
        scenes=config.scenes,
        tasks=config.tasks,
        per_scenario=config.per_scenario,
        trial_ids=config.trial_ids,
    )
    if not trials:
        raise BenchConfigError(
            f"no trials selected (scenes {', '.join(config.scenes)}, "
            f"tasks {', '.join(config.tasks)})"
        )
    return expand_jobs(config, trials, code_version=code_version())


