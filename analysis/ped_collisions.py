"""The pedestrian MPC planners' collisions, from stored benchmark rows (``docs/ped-collisions.md``).

Example::

    python -m analysis.ped_collisions                       # the committed rows, results/tables732
    python -m analysis.ped_collisions --against out/pedc    # a rerun of the colliding trials

It prints, for each planner of ``--planners`` found in ``--rows`` (a ``crowdnav bench --out``
folder; every part in its ``rows/``): the Table I summary (:func:`analysis.summary.summary_table`:
SR, MinD, PL as means over the scenarios; collision and time-out counts), then per planner the
trials that collided in ``--mode`` (default offline), their count per scene, and the
``crowdnav bench`` command that reruns exactly those trials. ``--against DIR`` reads the rows of
such a rerun and compares each of its trials with the stored row: outcome, step count and MinD.

``--trace`` reruns each listed collision with the same job (seed, trial, setting) and records the
controller's every step (:class:`RecordingController`, the registered one wrapped): how many of
the rollouts are collision-free under the cost's hit test, whether every rollout's first point
is inside an egg ("all hit"), and how far the chosen first step moves the robot towards the
nearest person (their forecast position at the next step; negative = towards). It prints one
line per trial, taken at the last step before contact, and checks that the traced run ends
like the stored row (outcome and step count).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from analysis.bench.config import BenchConfig, Sweep
from analysis.bench.jobs import Job, plan_jobs
from analysis.bench.runner import load_trajectories
from analysis.bench.store import read_parts
from analysis.errors import AnalysisError
from analysis.summary import format_summary, summary_table
from planners.mpc import Centres, EggCentres, RobotState, SamplingMpc, proximity_distances
from planners.registry import get_spec
from planners.sim.env import CrowdEnv, SimConfig
from planners.sim.episode import EpisodeResult, run_episode
from planners.stages import ControllerFactory, StageContext
from planners.types import Action, Planner

PLANNERS: tuple[str, ...] = (
    "ped-nopred", "ped-linear", "ped-sgan",
    "ped-nopred-boundary", "ped-linear-boundary", "ped-sgan-boundary",
)
"""The pedestrian planners of Table I and their boundary-cost variants."""

COMPARED: tuple[str, ...] = ("outcome", "steps", "min_ped_dist_all_m")
"""Per-trial columns a rerun must reproduce (MinD to 1e-9 m)."""


@dataclass(frozen=True)
class Collisions:
    """The trials of one planner that collided in one mode and perception."""

    planner: str
    mode: str
    perception: str
    trial_ids: tuple[int, ...]
    per_scene: dict[str, int]

    def rerun_command(self, out: str) -> str:
        """The ``crowdnav bench`` call that reruns these trials (the benchmark's defaults)."""
        ids = ",".join(str(i) for i in self.trial_ids)
        return (f"crowdnav bench --planners {self.planner} --modes {self.mode} --perception "
                f"{self.perception} --time-factor 6 --trial-ids {ids} --out {out}")


def load_rows(rows_dir: str | Path, planners: Sequence[str]) -> pd.DataFrame:
    """The stored rows of ``planners`` in the bench folder ``rows_dir``."""
    df = read_parts(rows_dir)
    if df.empty:
        raise AnalysisError(f"{Path(rows_dir) / 'rows'}: no stored rows")
    df = df[df["planner"].isin(planners)]
    order = {p: i for i, p in enumerate(planners)}
    return df.assign(_order=df["planner"].map(order)).sort_values(
        ["_order", "mode", "trial_id"], kind="stable").drop(columns="_order").reset_index(drop=True)


def collisions(rows: pd.DataFrame, *, mode: str, perception: str = "perfect") -> list[Collisions]:
    """Per planner (in order of appearance), its colliding trials in ``mode`` x ``perception``."""
    part = rows[(rows["mode"] == mode) & (rows["perception"] == perception)]
    out = []
    for planner, g in part.groupby("planner", sort=False):
        hit = g[g["collision"].astype(bool)]
        out.append(Collisions(
            planner=str(planner), mode=mode, perception=perception,
            trial_ids=tuple(sorted(int(i) for i in hit["trial_id"])),
            per_scene={str(s): int(n) for s, n in hit["scene"].value_counts().sort_index().items()},
        ))
    return out


def compare(stored: pd.DataFrame, rerun: pd.DataFrame) -> pd.DataFrame:
    """One row per trial of ``rerun``: the stored and rerun values of :data:`COMPARED`, and
    ``same`` (outcome and steps equal, MinD within 1e-9 m). A rerun trial with no stored row
    raises :class:`AnalysisError`."""
    keys = ["planner", "mode", "perception", "trial_id"]
    both = rerun[[*keys, *COMPARED]].merge(stored[[*keys, *COMPARED]], on=keys, how="left",
                                          suffixes=("", "_stored"), indicator=True)
    lost = both[both["_merge"] != "both"]
    if not lost.empty:
        raise AnalysisError(f"no stored row for rerun trials {sorted(lost['trial_id'])}")
    both["same"] = (
        (both["outcome"] == both["outcome_stored"]) & (both["steps"] == both["steps_stored"])
        & ((both["min_ped_dist_all_m"] - both["min_ped_dist_all_m_stored"]).abs() <= 1e-9)
    )
    return both.drop(columns="_merge")


@dataclass
class _Recorder:
    """The registered controller, recording each command (a :class:`ControllerStage`)."""

    inner: SamplingMpc
    steps: list[dict[str, Any]]

    def command(self, robot_state: RobotState, shapes_over_time: np.ndarray, goal: np.ndarray,
                centres_m: Centres | None = None, people_m: np.ndarray | None = None) -> Action:
        action = self.inner.command(robot_state, shapes_over_time, goal, centres_m, people_m)
        pts = self.inner.rollouts_world(robot_state)  # (R, K, 2)
        _, hit = proximity_distances(pts, shapes_over_time, centres_m)  # (R, K)
        row: dict[str, Any] = {"free_rollouts": int((~hit[:, -1]).sum()),
                               "all_hit": bool(hit[:, 0].all()), "towards_m": float("nan")}
        ahead = centres_m.pos_m if isinstance(centres_m, EggCentres) else centres_m
        if ahead is not None and ahead.shape[1] and self.inner.last_index_ is not None:
            person = ahead[0][np.argmin(np.linalg.norm(ahead[0] - robot_state.pos_m, axis=1))]
            first = pts[self.inner.last_index_, 0]
            row["towards_m"] = float(np.linalg.norm(first - person)
                                     - np.linalg.norm(robot_state.pos_m - person))
        self.steps.append(row)
        return action


@dataclass(frozen=True)
class RecordingController:
    """A controller factory (:class:`~planners.stages.ControllerFactory`): the planner's own
    controller, wrapped to record every step into :attr:`steps`."""

    inner: ControllerFactory
    steps: list[dict[str, Any]] = field(default_factory=list)
    name: ClassVar[str] = "recording"

    def __call__(self, ctx: StageContext) -> Any:
        controller = self.inner(ctx)
        if not isinstance(controller, SamplingMpc):
            raise AnalysisError(f"--trace records the sampling MPC, not {type(controller)}")
        self.steps.clear()  # a reset (and the warm-up) starts a new record
        return _Recorder(controller, self.steps)


def job_episode(job: Job, planner: Planner, *,
                record: bool = False) -> tuple[EpisodeResult, CrowdEnv]:
    """``planner`` on ``job``'s trial, in its simulator setting and seed (as the benchmark
    runs it): the result and the simulator; ``record`` keeps the robot's and the people's
    positions."""
    tracks = load_trajectories(job.trial.scene, job.dataset_root, job.base_seed)
    env = CrowdEnv(tracks, SimConfig(mode=job.mode, perception=job.perception,  # type: ignore[arg-type]
                                     kinematics=planner.kinematics))
    return run_episode(env, planner, job.trial, seed=job.seed, record=record), env


def trace_job(job: Job) -> tuple[pd.DataFrame, str, int]:
    """Rerun ``job`` with its controller recorded: (one row per step, outcome, steps)."""
    spec = get_spec(job.planner).with_overrides(**dict(job.overrides))
    if spec.pipeline is None:
        raise AnalysisError(f"{job.planner} is not a composed MPC planner: nothing to trace")
    recorder = RecordingController(spec.pipeline.controller)
    spec = dataclasses.replace(spec, pipeline=dataclasses.replace(spec.pipeline,
                                                                  controller=recorder))
    planner = spec.build(spec)
    result, _ = job_episode(job, planner)
    if len(recorder.steps) != result.metrics.steps:
        raise AnalysisError(f"{job.describe()}: {len(recorder.steps)} commands recorded in "
                            f"{result.metrics.steps} steps")
    return pd.DataFrame(recorder.steps), result.metrics.outcome, result.metrics.steps


def stored_jobs(rows: pd.DataFrame, c: Collisions,
                sweep: Sweep = ()) -> Iterator[tuple[Job, pd.Series]]:
    """The benchmark job of each trial of ``c`` (in ``sweep``'s setting) with its stored row
    from ``rows`` (the first one where several settings are stored)."""
    config = BenchConfig(planners=(c.planner,), modes=(c.mode,), perceptions=(c.perception,),
                         trial_ids=c.trial_ids, sweep=sweep)
    jobs, _ = plan_jobs(config)
    stored = rows.set_index(["planner", "mode", "perception", "trial_id"])
    for job in jobs:
        row = stored.loc[(job.planner, job.mode, job.perception, job.trial.trial_id)]
        yield job, row.iloc[0] if isinstance(row, pd.DataFrame) else row


def trace(rows: pd.DataFrame, c: Collisions) -> pd.DataFrame:
    """Per colliding trial of ``c``: the traced run against its stored row and the recorded
    step before contact (``all_hit``, ``free_rollouts``, ``towards_m``) and how many steps in a
    row before contact were all hit (``all_hit_run``)."""
    out = []
    for job, row in stored_jobs(rows, c):
        steps, outcome, n = trace_job(job)
        last = steps.iloc[-1]
        run = int(steps["all_hit"][::-1].cumprod().sum())
        out.append({"trial_id": job.trial.trial_id, "scene": job.trial.scene,
                    "as_stored": outcome == row["outcome"] and n == row["steps"],
                    "all_hit": bool(last["all_hit"]), "all_hit_run": run,
                    "free_rollouts": int(last["free_rollouts"]),
                    "towards_m": float(last["towards_m"])})
    return pd.DataFrame(out)


def _print_trace(t: pd.DataFrame, planner: str) -> None:
    print(f"\ntrace {planner} (the step before contact; towards: the chosen first step's change "
          "of the distance to the nearest person, m)")
    print(f"{'trial':>6} {'scene':<6} {'as stored':>9} {'all hit':>7} {'run':>4} "
          f"{'free':>5} {'towards m':>10}")
    for r in t.itertuples(index=False):
        print(f"{r.trial_id:>6} {r.scene:<6} {str(r.as_stored):>9} {str(r.all_hit):>7} "
              f"{r.all_hit_run:>4} {r.free_rollouts:>5} {r.towards_m:>+10.2f}")
    towards = t["towards_m"] < 0
    print(f"{int(t['as_stored'].sum())} of {len(t)} as stored; all hit before contact in "
          f"{int(t['all_hit'].sum())}; chosen step towards the person in {int(towards.sum())} "
          f"({t.loc[towards, 'towards_m'].min():+.2f} to {t.loc[towards, 'towards_m'].max():+.2f}"
          " m)")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.ped_collisions",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="results/tables732", metavar="DIR",
                        help="bench folder of the stored rows (default results/tables732)")
    parser.add_argument("--planners", default=",".join(PLANNERS),
                        help="comma-separated planners (default the ped planners and variants)")
    parser.add_argument("--mode", default="offline", help="mode whose collisions are listed")
    parser.add_argument("--against", default=None, metavar="DIR",
                        help="a rerun's bench folder: compare its trials with the stored rows")
    parser.add_argument("--trace", action="store_true",
                        help="rerun each listed collision with its controller recorded")
    args = parser.parse_args(argv)
    rows = load_rows(args.rows, [p for p in args.planners.split(",") if p])
    print(f"rows: {args.rows} ({len(rows)} trials)")
    print(format_summary(summary_table(rows)))
    for c in collisions(rows, mode=args.mode):
        scenes = ", ".join(f"{s} {n}" for s, n in c.per_scene.items()) or "none"
        print(f"\n{c.planner} {c.mode}/{c.perception}: collisions {len(c.trial_ids)} ({scenes})")
        if c.trial_ids:
            print(f"  trials: {' '.join(str(i) for i in c.trial_ids)}")
            print(f"  rerun:  {c.rerun_command(f'out/pedc-{c.planner}')}")
        if args.trace and c.trial_ids:
            _print_trace(trace(rows, c), c.planner)
    if args.against:
        cmp = compare(rows, read_parts(args.against))
        print(f"\nrerun {args.against}: {int(cmp['same'].sum())} of {len(cmp)} trials as stored "
              "(outcome, steps, MinD)")
        for r in cmp[~cmp["same"]].itertuples(index=False):
            print(f"  {r.planner} trial {r.trial_id}: {r.outcome} {r.steps} steps "
                  f"(stored {r.outcome_stored} {r.steps_stored})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
