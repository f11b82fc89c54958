"""The matching simulation's configuration (:class:`MatchingConfig`), its folders, parts and
summary columns, and its error (:class:`MatchingError`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from analysis.errors import AnalysisError

FIELD_DIR = "field"
BENCH_DIR = "bench"
SUMMARY_FILE = "summary.csv"
PARTS: tuple[str, ...] = ("field simulation", "benchmark")
"""The ``part`` column of the summary: the sim field scene, and the ETH/UCY benchmark."""
FIELD_SCENARIOS: tuple[str, ...] = ("cross", "flow")
SUMMARY_COLUMNS: tuple[str, ...] = (
    "part", "planner", "runs_as", "scenario", "n", "SR", "collisions", "timeouts", "MinD_m",
    "PL_m", "duration_s", "step_ms",
)
BenchSource = Literal["auto", "synthetic"]


class MatchingError(AnalysisError, ValueError):
    """A matching simulation that cannot run (no planner, no known scenario, bad counts)."""


@dataclass(frozen=True)
class MatchingConfig:
    """One matching simulation.

    Attributes
    ----------
    planners : the study's planner names (conditions), registered ones.
    scenarios : the study's scenarios; those the sim field scene has (``cross``, ``flow``) run.
    seeds : seeds per planner x scenario x starting-position rotation (1..50).
    bench_per_scenario : benchmark trials per scene x task (0: no benchmark part; <= 50).
    out : the job's folder.
    base_seed : every seed derives from it.
    time_limit_s : a field run's time limit (the study app's 60 s).
    bench_source : ``auto`` (ETH/UCY when the data is present, else synthetic) or
        ``synthetic``.
    dataset_root : ETH/UCY root (None: :func:`planners.paths.dataset_root`).
    assignments : per field scenario (lower case), the starting-position assignments to run,
        ``a[g]`` the position of group ``g`` (the study's schedule's own, from
        :func:`studyapp.services.design.planned_assignments`); None: the cyclic rotations.
    params : planner config overrides for every field run (the agent's run ``params``, e.g.
        ``{"checkpoint": "out/rl/best_val.pt"}``); None: none.
    camera : the sim robot also has the simulated camera tracker
        (:data:`planners.camera.FIELD_CAMERA`): planners on tracked people run on its people,
        as on the field robot, instead of the scan clusters'.
    """

    planners: tuple[str, ...]
    scenarios: tuple[str, ...]
    out: str
    seeds: int = 5
    bench_per_scenario: int = 1
    base_seed: int = 0
    time_limit_s: float = 60.0
    bench_source: BenchSource = "auto"
    dataset_root: str | None = None
    assignments: Mapping[str, tuple[tuple[int, ...], ...]] | None = None
    camera: bool = False
    params: Mapping[str, Any] | None = None
    field_scenarios: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        from planners.agent.planning import registered_name
        from planners.errors import RequestFieldError

        object.__setattr__(self, "planners", tuple(self.planners))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        if not self.planners:
            raise MatchingError("planners: the study names no planner")
        for name in self.planners:
            try:
                registered_name(name)
            except RequestFieldError as exc:
                raise MatchingError(f"planners: {exc}") from None
        known = tuple(s for s in self.scenarios if s.lower() in FIELD_SCENARIOS)
        if not known:
            raise MatchingError(f"scenarios: none of {', '.join(self.scenarios)} is a sim "
                                f"field scenario ({', '.join(FIELD_SCENARIOS)})")
        object.__setattr__(self, "field_scenarios", tuple(s.lower() for s in known))
        if self.assignments is not None:
            object.__setattr__(self, "assignments", _checked_assignments(
                self.assignments, self.field_scenarios))
        if not 1 <= self.seeds <= 50:
            raise MatchingError(f"seeds: must be 1..50, got {self.seeds}")
        if not 0 <= self.bench_per_scenario <= 50:
            raise MatchingError(f"bench_per_scenario: must be 0..50, got "
                                f"{self.bench_per_scenario}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise MatchingError(f"time_limit_s: must be > 0, got {self.time_limit_s}")
        if self.bench_source not in ("auto", "synthetic"):
            raise MatchingError(f"bench_source: auto or synthetic, got {self.bench_source!r}")

    @property
    def out_dir(self) -> Path:
        return Path(self.out)

    def scenario_assignments(self, scenario: str) -> tuple[tuple[int, ...], ...]:
        """The assignments run in field scenario ``scenario``: group ``g`` at ``a[g]``."""
        if self.assignments is not None:
            return self.assignments[scenario]
        from planners.agent.field import FIELD

        n = len(FIELD.starts(scenario))
        return tuple(tuple((g + r) % n for g in range(n)) for r in range(n))

    @property
    def synthetic(self) -> bool:
        """Whether the benchmark part runs on the built-in synthetic scene (asked for, or the
        ETH/UCY data or the G-MPC trial list is absent)."""
        from planners.paths import benchmarks_root, dataset_root

        if self.bench_source == "synthetic":
            return True
        root = dataset_root(self.dataset_root)
        return root is None or not root.is_dir() or benchmarks_root() is None

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration (JSON-ready), stored with the results."""
        d = asdict(self)
        d["synthetic"] = self.synthetic
        return d


def _checked_assignments(given: Mapping[str, Sequence[Sequence[int]]],
                         scenarios: tuple[str, ...]) -> dict[str, tuple[tuple[int, ...], ...]]:
    """``given`` keyed by lower-case scenario, each assignment a permutation of the scenario's
    starting positions; :class:`MatchingError` naming the scenario otherwise."""
    from planners.agent.field import FIELD

    by_name = {str(k).lower(): v for k, v in given.items()}
    out = {}
    for scenario in scenarios:
        n = len(FIELD.starts(scenario))
        rows = tuple(dict.fromkeys(tuple(int(p) for p in a) for a in by_name.get(scenario, ())))
        if not rows:
            raise MatchingError(f"assignments: none given for scenario {scenario}")
        for a in rows:
            if sorted(a) != list(range(n)):
                raise MatchingError(f"assignments: {list(a)} of scenario {scenario} is not a "
                                    f"permutation of its {n} starting positions")
        out[scenario] = rows
    return out
