"""The grid as jobs: trial loading and selection, per-job seeds and keys, the code version."""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import subprocess
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.bench.config import BenchConfig
from analysis.errors import BenchConfigError
from planners.registry import PLANNERS, get_spec
from planners.types import BenchmarkTrial


@dataclass(frozen=True)
class Job:
    """One episode to run: a planner in one setting on one trial."""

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


def planner_config_json(name: str) -> str:
    """The planner's resolved configuration (``PlannerSpec.describe()``) as sorted JSON."""
    return json.dumps(get_spec(name).describe(), sort_keys=True, default=_json_default)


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
    """The grid as jobs (planner x mode x perception x trial, in that nesting order).

    ``trials`` must already be selected (:func:`select_trials`). Returns ``(jobs, excluded)``;
    ``excluded`` names each planner/perception pair left out because the planner's spec does not
    list that perception (e.g. ``"ped-linear/lidar"``).
    """
    jobs: list[Job] = []
    excluded: list[str] = []
    for name in config.planners:
        spec = PLANNERS[name]
        cfg = planner_config_json(name)
        for perception in config.perceptions:
            if perception not in spec.perceptions:
                excluded.append(f"{name}/{perception}")
                continue
            for mode in config.modes:
                for t in trials:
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
                        )
                    )
    return jobs, excluded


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


