"""How a holonomic policy's benchmark collisions happen (issue 23: "the remaining collisions
explained"), from stored benchmark rows.

Example::

    python -m analysis.rl_collisions --rows results/tables732            # the committed policy
    python -m analysis.rl_collisions --rows out/rl23-bench --sweep checkpoint=out/rl23/best_val.pt

For the colliding trials of ``--planner`` (default crowdattn-rl) in ``--mode`` (default offline,
perfect perception) it reruns each one with the same job (seed, trial, setting; the
:mod:`analysis.ped_collisions` rows and jobs) recording the robot and the people
(:func:`planners.sim.episode.run_episode` with ``record``), checks that the rerun ends as the
stored row, and describes the last step, the one in contact:

- ``speed_mps``: the robot's speed over that step; ``closing_mps``: its velocity towards the
  person hit (the nearest person at contact), positive = towards; ``person_closing_mps``: the
  person's velocity towards the robot;
- ``robot_drove_in``: the robot closed in faster than 0.2 m/s (else the person walked into a
  robot that was not closing in);
- ``relation``: where the person was and how it walked, relative to the robot's direction of
  travel over the last second: ``ahead, same way`` (in front, walking within 60 deg of the
  robot's way), ``oncoming`` (walking against it within 60 deg), ``crossing``, ``from behind``
  (the person was behind the robot's centre line), ``standing`` (person under 0.2 m/s);
- ``squeeze``: two or more people within 1.0 m of the robot's centre at contact;
- ``dist_1s_m``: the distance to that person one second before contact.

It prints one line per trial and the counts; ``--csv FILE`` writes the table.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.bench.config import Sweep, parse_sweep
from analysis.bench.jobs import Job
from analysis.ped_collisions import collisions, job_episode, load_rows, stored_jobs
from planners.registry import make_planner

SQUEEZE_M = 1.0
DROVE_IN_MPS = 0.2
STANDING_MPS = 0.2
COS_60 = 0.5


def anatomy(robot_xy: np.ndarray, ped_step: np.ndarray, ped_id: np.ndarray,
            ped_xy: np.ndarray, *, dt_s: float) -> dict[str, object]:
    """The contact step of one recorded episode (see the module docstring).

    Parameters
    ----------
    robot_xy : (T + 1, 2) robot positions, m; ped_step, ped_id : (K,) int64; ped_xy : (K, 2) m:
        the recorded people (``EpisodeResult``); dt_s : the step, s.
    """
    t = robot_xy.shape[0] - 1
    if t < 1:
        raise ValueError("an episode of at least one step is needed")
    robot = robot_xy[t]
    v_r = (robot_xy[t] - robot_xy[t - 1]) / dt_s
    back = max(0, t - round(1.0 / dt_s))
    way = robot_xy[t] - robot_xy[back]
    way = way / max(float(np.hypot(*way)), 1e-9)
    now = ped_step == t
    ids, pos = ped_id[now], ped_xy[now]
    dist = np.hypot(*(pos - robot).T)
    j = int(np.argmin(dist))
    pid, p = int(ids[j]), pos[j]
    prev = (ped_step == t - 1) & (ped_id == pid)
    v_p = (p - ped_xy[prev][0]) / dt_s if prev.any() else np.zeros(2)
    e = (p - robot) / max(float(dist[j]), 1e-9)
    earlier = (ped_step == back) & (ped_id == pid)
    rb = robot_xy[back]
    d1 = float(np.hypot(*(ped_xy[earlier][0] - rb))) if earlier.any() else float("nan")
    speed_p = float(np.hypot(*v_p))
    if float(e @ way) < 0:
        relation = "from behind"
    elif speed_p < STANDING_MPS:
        relation = "standing"
    else:
        c = float(v_p @ way) / speed_p
        relation = "ahead, same way" if c > COS_60 else "oncoming" if c < -COS_60 else "crossing"
    closing = float(v_r @ e)
    return {"speed_mps": float(np.hypot(*v_r)), "closing_mps": closing,
            "person_closing_mps": float(-(v_p @ e)), "robot_drove_in": closing > DROVE_IN_MPS,
            "relation": relation, "squeeze": int((dist < SQUEEZE_M).sum()) >= 2,
            "dist_m": float(dist[j]), "dist_1s_m": d1}


def trace_job(job: Job) -> tuple[dict[str, object], str, int]:
    """Rerun ``job`` recorded: (its contact anatomy, outcome, steps)."""
    planner = make_planner(job.planner, **dict(job.overrides))
    result, env = job_episode(job, planner, record=True)
    assert result.robot_xy is not None and result.ped_step is not None
    assert result.ped_id is not None and result.ped_xy is not None
    a = anatomy(result.robot_xy, result.ped_step, result.ped_id, result.ped_xy,
                dt_s=env.config.dt_s)
    return a, result.metrics.outcome, result.metrics.steps


def explain(rows: pd.DataFrame, *, planner: str, mode: str, sweep: Sweep = ()) -> pd.DataFrame:
    """One row per colliding trial of ``planner`` in ``mode`` (perfect perception): the
    rerun's anatomy and ``as_stored`` (same outcome and step count as the stored row)."""
    (c,) = collisions(rows[rows["planner"] == planner], mode=mode)
    out = []
    for job, row in stored_jobs(rows, c, sweep):
        a, outcome, n = trace_job(job)
        out.append({"trial_id": job.trial.trial_id, "scene": job.trial.scene,
                    "task": job.trial.task,
                    "as_stored": outcome == row["outcome"] and n == row["steps"], **a})
    return pd.DataFrame(out)


def summary(t: pd.DataFrame) -> str:
    """The counts behind the table (one paragraph)."""
    n = len(t)
    drove = t["robot_drove_in"]
    rel = t["relation"].value_counts()
    return (f"{n} collisions ({int(t['as_stored'].sum())} reproduce as stored); the robot drove "
            f"in: {int(drove.sum())} (median speed {t.loc[drove, 'speed_mps'].median():.2f} "
            f"m/s), walked into: {n - int(drove.sum())}; squeezes: {int(t['squeeze'].sum())}; "
            + ", ".join(f"{k}: {v}" for k, v in rel.items())
            + f"; distance 1 s before: median {t['dist_1s_m'].median():.2f} m")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.rl_collisions",
                                description=__doc__.splitlines()[0])
    p.add_argument("--rows", default="results/tables732", help="a crowdnav bench folder")
    p.add_argument("--planner", default="crowdattn-rl")
    p.add_argument("--mode", default="offline", choices=("offline", "online"))
    p.add_argument("--sweep", action="append", default=[], metavar="KEY=VALUE",
                   help="the setting the rows were run with (e.g. checkpoint=PATH)")
    p.add_argument("--csv", default=None, help="write the table here")
    args = p.parse_args(argv)
    sweep = tuple(parse_sweep(s) for s in args.sweep)
    rows = load_rows(args.rows, [args.planner])
    t = explain(rows, planner=args.planner, mode=args.mode, sweep=sweep)
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        print(t.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    print(summary(t))
    if args.csv:
        Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
        t.to_csv(args.csv, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
