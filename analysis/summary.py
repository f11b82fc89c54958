"""The benchmark summary in the paper's table layout.

:func:`summary_table` takes the long per-trial table of :mod:`analysis.bench` (one row per
planner x setting x trial) and returns one row per planner x mode x perception. Like the paper,
each metric is the mean over the scenarios (scene x task; 10 for the full benchmark) of the
per-scenario means, so a scenario with many trials (ZARA2 Cross) weighs as much as one with few.
All trials enter every metric (MinD and PL of failed trials included).

MinD is the paper's: the smallest robot-pedestrian centre distance over every pedestrian in
every frame, t = 0 and pedestrians that just appeared included (the per-trial
``min_ped_dist_all_m``). ``MinD_collidable_m`` is the same over the pedestrians that can collide
(past their 1 s appearance grace, ``min_ped_dist_m``), an extra column: it is 0.1-0.25 m larger
where pedestrians appear next to the robot. Reports read the per-trial column of a summary
column from :data:`METRICS` / :data:`EXTRA_METRICS` (e.g. ``METRICS["MinD_m"]``).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

SETTING: tuple[str, ...] = ("planner", "mode", "perception")
SCENARIO: tuple[str, ...] = ("scene", "task")

METRICS: dict[str, str] = {
    "SR": "success",
    "MinD_m": "min_ped_dist_all_m",
    "PL_m": "path_length_m",
    "time_s": "planner_time_mean_s",
}
"""Summary column -> per-trial column it averages (the paper's metrics; MinD over everyone)."""

EXTRA_METRICS: dict[str, str] = {"MinD_collidable_m": "min_ped_dist_m"}
"""Extra summary columns -> per-trial column: MinD over the pedestrians past their grace."""

SUMMARY_COLUMNS: tuple[str, ...] = (
    *SETTING,
    "n_scenarios",
    "n_trials",
    *METRICS,
    *EXTRA_METRICS,
    "collisions",
    "timeouts",
)


def summary_table(trials_df: pd.DataFrame) -> pd.DataFrame:
    """Per planner and setting: mean over scenario means of SR, MinD, PL, time per step.

    Parameters
    ----------
    trials_df : one row per trial with columns ``planner, mode, perception, scene, task,
        success, collision, timeout, min_ped_dist_all_m, min_ped_dist_m, path_length_m,
        planner_time_mean_s`` (booleans may be bool or 0/1).

    Returns
    -------
    DataFrame with columns :data:`SUMMARY_COLUMNS`: ``n_scenarios`` (scene x task cells),
    ``n_trials``, ``SR`` (success rate), ``MinD_m`` (m, over every pedestrian), ``PL_m`` (m),
    ``time_s`` (planner seconds per step), ``MinD_collidable_m`` (m, pedestrians past their
    grace), ``collisions`` and ``timeouts`` (counts over all trials). Rows keep the order in
    which the settings first appear.
    """
    averaged = {**METRICS, **EXTRA_METRICS}
    needed = {*SETTING, *SCENARIO, *averaged.values(), "collision", "timeout"}
    missing = sorted(needed - set(trials_df.columns))
    if missing:
        raise ValueError(f"trials table lacks columns: {', '.join(missing)}")
    if trials_df.empty:
        return pd.DataFrame(columns=list(SUMMARY_COLUMNS))
    df = trials_df.copy()
    for col in ("success", "collision", "timeout"):
        df[col] = df[col].astype(float)
    keys = list(SETTING)
    per_scenario = df.groupby([*keys, *SCENARIO], sort=False)[list(averaged.values())].mean()
    means = per_scenario.groupby(level=keys, sort=False).mean()
    means = means.rename(columns={v: k for k, v in averaged.items()})
    grouped = df.groupby(keys, sort=False)
    counts = pd.DataFrame(
        {
            "n_scenarios": per_scenario.groupby(level=keys, sort=False).size(),
            "n_trials": grouped.size(),
            "collisions": grouped["collision"].sum().astype(int),
            "timeouts": grouped["timeout"].sum().astype(int),
        }
    )
    out = counts.join(means).reset_index()
    return out[list(SUMMARY_COLUMNS)]


def _fmt_time(value: float) -> str:
    return "<0.001" if value < 0.001 else f"{value:.3f}"


def format_summary(summary: pd.DataFrame) -> str:
    """The summary as a fixed-width text table (SR 3 decimals, MinD/PL in m, time in s)."""
    header = (
        f"{'planner':<16} {'mode':<8} {'percept':<8} {'scen':>4} {'n':>5} "
        f"{'SR':>6} {'MinD m':>7} {'PL m':>7} {'time s':>7} {'coll':>5} {'t/o':>5}"
    )
    lines = [header, "-" * len(header)]
    for r in summary.itertuples(index=False):
        lines.append(
            f"{r.planner:<16} {r.mode:<8} {r.perception:<8} {r.n_scenarios:>4d} "
            f"{r.n_trials:>5d} {r.SR:>6.3f} {r.MinD_m:>7.3f} {r.PL_m:>7.2f} "
            f"{_fmt_time(r.time_s):>7} {r.collisions:>5d} {r.timeouts:>5d}"
        )
    return "\n".join(lines)


def write_summary(trials_df: pd.DataFrame, out_dir: str | Path) -> tuple[pd.DataFrame, Path]:
    """Compute :func:`summary_table` and write it to ``out_dir/summary.csv``."""
    summary = summary_table(trials_df)
    path = Path(out_dir) / "summary.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    summary.to_csv(path, index=False)
    return summary, path
