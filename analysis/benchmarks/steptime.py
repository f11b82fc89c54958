"""``crowdnav steptime``: per-planner step time with its stage breakdown, on one thread.

Records observations (:mod:`analysis.recorded`: perfect and LiDAR, three trials per scene;
``eth``, ``zara1``, ``univ`` when the data is present, else the synthetic scene), replays
them through each planner with ``torch.set_num_threads(1)``, and prints per scene and
perception, then over all scenes, the median per-step planner time (the sum of
``PlanResult.timings_s``) in ms, the median of each stage (perception, grouping,
representation, prediction, MPC; medians, so they need not add up to the total), and the
ratio of each planner's median to group-linear's measured in the same run. For LiDAR it also
prints edge-MPC's scan -> pentagons rate: 1 / median(perception + grouping + representation).

Each planner first runs a few unmeasured steps (``--warmup``; 0 measures the process's very
first step too: the MPC planners warm up in ``reset`` themselves). ``first ms`` is the slowest
first step of a trial (the step right after ``reset``). The machine may be shared: compare
ratios rather than absolute times, and rerun on a quiet one.
``--out FILE`` writes the per-step rows (CSV or Parquet by extension). ``--trial-ids I,J,...``
records those trials (rows of the G-MPC list, as ``crowdnav bench --trial-ids``) instead of
``--trials`` spread over each scene's list.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from analysis.recorded import RecordedTrial, default_scenes, record_scene
from planners.types import STAGES

REFERENCE_PLANNER = "group-linear"
GOALS_MS = {"edge-mpc": 5.0}  # issue goal: <= 5 ms median on one core (<= 10 ms on UNIV)
SCAN_RATE_GOAL_HZ = 200.0


@dataclass(frozen=True)
class SteptimeConfig:
    """One ``crowdnav steptime`` run (flags of the same names; see the module docstring).

    planners : registry names (None: every planner but ``straight``); scenes : None for
    eth, zara1, univ with the dataset, else synthetic; perception : ``perfect`` and/or
    ``lidar`` (each planner only where it runs); trials : recorded trials per scene; steps :
    steps per trial at most; warmup : unmeasured steps per planner; data_root : ETH/UCY root;
    out : write the per-step rows (.csv or .parquet); trial_ids : record these trials of the
    scenes instead of ``trials`` per scene (an id in none of the scenes is an error).
    """

    planners: tuple[str, ...] | None = None
    scenes: tuple[str, ...] | None = None
    perception: tuple[str, ...] = ("perfect", "lidar")
    trials: int = 3
    steps: int = 80
    warmup: int = 3
    data_root: str | None = None
    seed: int = 0
    out: str | None = None
    trial_ids: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.trial_ids is not None and not self.trial_ids:
            raise AnalysisError("--trial-ids is empty")
        for p in self.perception:
            if p not in ("perfect", "lidar"):
                raise AnalysisError(f"--perception must be perfect and/or lidar, not {p!r}")


def time_planner(
    name: str, recordings: Sequence[RecordedTrial], *, warmup: int = 3
) -> list[dict[str, float | str | int]]:
    """Replay ``recordings`` through a fresh planner ``name``; one row per measured step."""
    from planners.registry import make_planner

    planner = make_planner(name)
    rows: list[dict[str, float | str | int]] = []
    if recordings and warmup > 0:
        rec = recordings[0]
        planner.reset(scene=rec.scene, goal_m=rec.goal_m, dt_s=rec.dt_s)
        for obs in rec.observations[:warmup]:
            planner.act(obs)
    for rec in recordings:
        planner.reset(scene=rec.scene, goal_m=rec.goal_m, dt_s=rec.dt_s)
        for step, obs in enumerate(rec.observations):
            n = obs.scan_m.shape[0] if obs.scan_m is not None else obs.ped_pos_m.shape[0]
            result = planner.act(obs)
            row: dict[str, float | str | int] = {
                "planner": name, "scene": rec.scene, "perception": rec.perception,
                "trial_id": rec.trial_id, "step": step, "n_entities": int(n),
                "total_ms": result.total_s * 1e3,
            }
            for stage in STAGES:
                row[f"{stage}_ms"] = result.timings_s.get(stage, 0.0) * 1e3
            rows.append(row)
    return rows


def summarise(rows: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Median total and stage times per ``by`` + planner, and the ratio to group-linear."""
    cols = ["total_ms"] + [f"{s}_ms" for s in STAGES]
    med = rows.groupby([*by, "planner"], sort=False)[cols].median().reset_index()
    med["steps"] = rows.groupby([*by, "planner"], sort=False).size().to_numpy()
    # the worst first step of a trial (right after reset; with --warmup 0 the process's first)
    if "step" in rows:
        first = rows[rows["step"] == 0].groupby([*by, "planner"], sort=False)["total_ms"].max()
        med = med.merge(first.rename("first_ms").reset_index(), on=[*by, "planner"], how="left")
    else:
        med["first_ms"] = np.nan
    ref = med.loc[med["planner"] == REFERENCE_PLANNER, [*by, "total_ms"]]
    med = med.merge(ref.rename(columns={"total_ms": "ref_ms"}), on=list(by), how="left")
    med["ratio_to_group_linear"] = med["total_ms"] / med["ref_ms"]
    med = med.drop(columns="ref_ms")
    return med


def scan_rate(rows: pd.DataFrame) -> float:
    """edge-MPC's scan -> pentagons rate (Hz) over its LiDAR steps (NaN without any)."""
    sel = rows[(rows["planner"] == "edge-mpc") & (rows["perception"] == "lidar")]
    if sel.empty:
        return float("nan")
    front = sel["perception_ms"] + sel["grouping_ms"] + sel["representation_ms"]
    return 1e3 / float(front.median())


def _print_table(df: pd.DataFrame, by: Sequence[str], file: TextIO = sys.stdout) -> None:
    header = [*by, "planner", "steps", "median ms", "first ms", *STAGES, "x group-linear"]
    widths = [max(8, len(h)) for h in header]
    widths[len(by)] = 13
    print("  ".join(h.rjust(w) if i > len(by) else h.ljust(w)
                    for i, (h, w) in enumerate(zip(header, widths, strict=True))), file=file)
    for _, r in df.iterrows():
        cells = [str(r[b]) for b in by] + [str(r["planner"]), str(int(r["steps"])),
                                            f"{r['total_ms']:.2f}", f"{r['first_ms']:.2f}"]
        cells += [f"{r[f'{s}_ms']:.2f}" for s in STAGES]
        ratio = r["ratio_to_group_linear"]
        cells.append("-" if not np.isfinite(ratio) else f"{ratio:.2f}")
        print("  ".join(c.rjust(w) if i > len(by) else c.ljust(w)
                        for i, (c, w) in enumerate(zip(cells, widths, strict=True))), file=file)


def run(config: SteptimeConfig) -> int:
    """Record, time and print the tables of ``config``; 1 if nothing was timed."""
    import torch

    from planners.registry import PLANNERS, get_spec

    torch.set_num_threads(1)
    names = config.planners or [n for n in PLANNERS if n != "straight"]
    for n in names:
        get_spec(n)  # unknown names fail before any work
    scenes = config.scenes or list(default_scenes(config.data_root))
    t0 = time.perf_counter()
    recordings = {
        (scene, p): record_scene(scene, p, n_trials=config.trials, max_steps=config.steps,
                                 root=config.data_root, seed=config.seed,
                                 trial_ids=config.trial_ids)
        for scene in scenes for p in config.perception
    }
    if config.trial_ids is not None:
        found = {r.trial_id for recs in recordings.values() for r in recs}
        missing = sorted(set(config.trial_ids) - found)
        if missing:
            raise AnalysisError(f"--trial-ids {', '.join(map(str, missing))}: not a trial of "
                                f"the scenes {', '.join(scenes)}")
    print(f"recorded {sum(len(r.observations) for v in recordings.values() for r in v)} "
          f"observations ({', '.join(scenes)}; {', '.join(config.perception)}) in "
          f"{time.perf_counter() - t0:.1f} s; one torch thread; the machine may be shared")
    rows: list[dict[str, float | str | int]] = []
    from tqdm import tqdm

    jobs = [(n, s, p) for n in names for s in scenes for p in config.perception
            if p in PLANNERS[n].perceptions]
    for name, scene, p in tqdm(jobs, desc="planners", unit="run", file=sys.stderr):
        rows.extend(time_planner(name, recordings[(scene, p)], warmup=config.warmup))
    df = pd.DataFrame(rows)
    if df.empty:
        print("nothing to time")
        return 1
    per_scene = summarise(df, ["scene", "perception"])
    overall = summarise(df, ["perception"])
    print("\nper scene (median per-step planner time, ms):")
    _print_table(per_scene, ["scene", "perception"])
    print("\nall scenes:")
    _print_table(overall, ["perception"])
    rate = scan_rate(df)
    if np.isfinite(rate):
        ok = "meets" if rate >= SCAN_RATE_GOAL_HZ else "misses"
        print(f"\nLiDAR scan -> pentagons (edge-mpc perception + grouping + representation): "
              f"{rate:.0f} Hz median ({ok} the {SCAN_RATE_GOAL_HZ:.0f} Hz goal)")
    for name, goal in GOALS_MS.items():
        for _, r in per_scene[per_scene["planner"] == name].iterrows():
            limit = 2 * goal if r["scene"] == "univ" else goal
            flag = "ok" if r["total_ms"] <= limit else "OVER"
            print(f"goal {name} {r['scene']}/{r['perception']}: {r['total_ms']:.2f} ms "
                  f"<= {limit:.0f} ms: {flag}")
    if config.out:
        out = Path(config.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix == ".parquet":
            df.to_parquet(out, index=False)
        else:
            df.to_csv(out, index=False)
        print(f"wrote {len(df)} rows to {out}")
    return 0
