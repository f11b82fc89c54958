"""The benchmark report's layout, shared by the HTML report (:mod:`analysis.report.bench`) and
its tables as files (:mod:`analysis.report.bench_tables`) without either importing the other:
the tables and settings it shows, the planners' order and sections (:func:`planner_place`,
:func:`sort_rows`) and the record the report is rendered from (:class:`BenchReport`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import pandas as pd

from analysis.paper import TABLE_I_PERFECT, TABLE_II_LIDAR
from analysis.summary import METRICS
from planners.types import SCENES, TASKS

TABLES: tuple[tuple[str, str, str], ...] = (
    ("I", "perfect", "Table I: perfect perception"),
    ("II", "lidar", "Table II: LiDAR perception"),
)
METRIC_LABELS: dict[str, str] = {"SR": "SR", "MinD_m": "MinD (m)", "PL_m": "PL (m)",
                                 "time_s": "time (s)"}
PERCEPTIONS: tuple[str, ...] = ("perfect", "lidar")
MODES: tuple[str, ...] = ("offline", "online")
TRIAL: tuple[str, ...] = ("scene", "task", "trial_id")
"""The columns that name one trial of the list (the same trial in every setting)."""
LEARNED_BASELINES: tuple[str, ...] = ("crowdattn-rl",)
"""Rows of the paper's Table I that are not MPC methods: listed after the paper's methods."""


# --------------------------------------------------------------------------- order
PlannerKind = Literal["paper", "learned", "variant", "other"]
SECTION_HEADINGS: dict[str, str] = {
    "variant": "Variants of the paper's methods (ours, not methods of the paper)",
    "other": "Planners not in the paper",
}


def paper_methods(perception: str | None = None) -> list[str]:
    """The paper's methods in its table's order: Table I for ``perfect``, Table II for
    ``lidar``, None: Table I's then the LiDAR-only ones. Learned baselines left out."""
    tables = {"perfect": [TABLE_I_PERFECT], "lidar": [TABLE_II_LIDAR]}.get(
        perception or "", [TABLE_I_PERFECT, TABLE_II_LIDAR])
    names = dict.fromkeys(n for t in tables for n in t)
    return [n for n in names if n not in LEARNED_BASELINES]


@dataclass(frozen=True)
class PlannerPlace:
    """Where a planner's row goes in a table for one perception.

    ``kind``: ``paper`` (a method of the paper's table), ``learned`` (crowdattn-rl),
    ``variant`` (``<base>-<suffix>`` of a paper method ``base``, ours) or ``other``;
    ``rank`` sorts the rows.
    """

    name: str
    kind: PlannerKind
    rank: tuple[int, int, str]
    base: str | None = None

    @property
    def extra(self) -> bool:
        """A row below the separator (not one of the paper's rows)."""
        return self.kind in ("variant", "other")

    @property
    def label(self) -> str:
        """The tag shown beside the name ("" for the paper's methods)."""
        return {"paper": "", "learned": "learned baseline",
                "variant": f"variant of {self.base} (ours, not in the paper)",
                "other": "not in the paper"}[self.kind]


def planner_place(name: str, perception: str | None = None) -> PlannerPlace:
    """Kind and sort rank of ``name`` in a table of ``perception`` (see the module doc)."""
    methods = paper_methods(perception)
    if name in methods:
        return PlannerPlace(name, "paper", (0, methods.index(name), ""))
    if name in LEARNED_BASELINES:
        return PlannerPlace(name, "learned", (1, LEARNED_BASELINES.index(name), ""))
    everyone = paper_methods()
    base = max((m for m in everyone if name.startswith(f"{m}-")), key=len, default=None)
    if base is not None:
        pos = methods.index(base) if base in methods else len(methods) + everyone.index(base)
        return PlannerPlace(name, "variant", (2, pos, name), base)
    return PlannerPlace(name, "other", (3, 0, name))


def order_planners(names: Iterable[str], perception: str | None = None) -> list[str]:
    """The distinct ``names`` in the report's order for ``perception`` (the one ordering of
    every table and figure of the report)."""
    return sorted(dict.fromkeys(names), key=lambda n: planner_place(n, perception).rank)


def setting_key(mode: str, perception: str) -> tuple[int, str, int, str]:
    """Sort key of a setting: perfect before LiDAR, offline before online, others after."""
    p = PERCEPTIONS.index(perception) if perception in PERCEPTIONS else len(PERCEPTIONS)
    m = MODES.index(mode) if mode in MODES else len(MODES)
    return p, perception, m, mode


def section_of(places: Sequence[PlannerPlace]) -> int:
    """0: the paper's rows; 1: a variant in it; 2: a planner not in the paper in it."""
    return max(({"variant": 1, "other": 2}.get(p.kind, 0) for p in places), default=0)


def sort_rows(df: pd.DataFrame, planners: Sequence[str] = ("planner",)) -> pd.DataFrame:
    """Rows of a table with ``mode``, ``perception`` and the planner column(s) ``planners``
    in report order: by setting, then section (the paper's rows, rows with a variant, rows
    with a planner not in the paper), then the planners' ranks. Adds ``extra`` (a row below
    the separator) and ``heading``: a separator's text on the first row of each section
    after the paper's and on the first row of each setting after the first, else ""."""
    if df.empty:
        return df.assign(extra=pd.Series(dtype=bool), heading=pd.Series(dtype=str))
    records = df.to_dict("records")
    places = [[planner_place(r[c], r["perception"]) for c in planners] for r in records]
    settings = [setting_key(r["mode"], r["perception"]) for r in records]
    sections = [section_of(p) for p in places]
    order = sorted(range(len(df)), key=lambda i: (settings[i], sections[i],
                                                  [x.rank for x in places[i]]))
    headings: list[str] = []
    last: tuple[Any, ...] | None = None
    for i in order:
        here = (settings[i], sections[i])
        if here == last:
            headings.append("")
        elif sections[i]:
            headings.append(SECTION_HEADINGS[("", "variant", "other")[sections[i]]])
        else:  # a new setting (after the first): its name
            headings.append(f"{records[i]['mode']} / {records[i]['perception']}"
                            if last is not None else "")
        last = here
    return df.iloc[order].reset_index(drop=True).assign(
        extra=[sections[i] > 0 for i in order], heading=headings)


def scenario_key(scene: str, task: str) -> tuple[int, str, int, str]:
    """Sort key of a scenario: the scenes and tasks in :data:`planners.types.SCENES` /
    ``TASKS`` order (the paper's), others after."""
    s = SCENES.index(scene) if scene in SCENES else len(SCENES)
    t = TASKS.index(task) if task in TASKS else len(TASKS)
    return s, scene, t, task


@dataclass
class BenchReport:
    """What the template gets (see ``analysis/report/templates/bench.html``)."""

    title: str
    source: str
    created: str
    n_trials: int
    planners: list[str]
    summary: pd.DataFrame
    full_trials: int
    """Distinct trials in the data: the count of a complete setting."""
    incomplete: list[str]
    """One line per setting with fewer trials (:func:`incomplete_settings`)."""
    paper_tables: list[dict[str, Any]]
    tost: pd.DataFrame
    tost_conclusions: list[str]
    margins: dict[str, float]
    alpha: float
    ratio: pd.DataFrame
    ratio_conclusion: str
    scenarios: list[dict[str, Any]]
    steptime_figure: str | None
    steptime: pd.DataFrame
    trajectories: list[dict[str, Any]] = field(default_factory=list)
    mind_column: str = METRICS["MinD_m"]
