"""The paper's simulation results (Tables I and II) as data, and a side-by-side comparison.

Values are those of REFERENCE.md section 3 (Wang & Steinfeld). Each row is one planner in one
setting: ``SR`` (success rate), ``MinD_m`` and ``PL_m`` (metres), ``time_s`` (planner seconds
per step, measured on a Xeon Silver 4214R + RTX 3090). The paper prints "<0.001" for the
fastest methods; those rows carry ``time_s = 0.001`` and ``time_below = True``.
"""

from __future__ import annotations

import pandas as pd

# method -> (offline SR, MinD, PL, time), (online SR, MinD, PL, time); time None = "<0.001"
_Cells = tuple[float, float, float, float | None]

TABLE_I_PERFECT: dict[str, tuple[_Cells, _Cells]] = {
    "ped-nopred": ((0.992, 1.218, 18.32, None), (1.000, 1.300, 18.51, None)),
    "ped-linear": ((0.998, 1.398, 18.12, None), (0.999, 1.464, 18.14, None)),
    "ped-sgan": ((0.963, 1.329, 17.79, 0.051), (0.992, 1.420, 18.23, 0.050)),
    "group-nopred": ((0.994, 1.560, 22.68, 0.042), (0.993, 1.672, 23.56, 0.037)),
    "group-linear": ((0.998, 1.677, 22.46, 0.332), (0.998, 1.810, 23.27, 0.284)),
    "group-sgan": ((0.993, 1.659, 22.87, 0.389), (0.993, 1.816, 23.14, 0.359)),
    "group-conv": ((0.998, 1.622, 22.71, 0.841), (0.998, 1.795, 23.21, 0.571)),
    "edge-mpc": ((0.971, 1.578, 22.29, 0.190), (0.998, 1.752, 22.76, 0.153)),
    "crowdattn-rl": ((0.982, 0.809, 14.98, 0.074), (1.000, 0.921, 14.02, 0.073)),
}
"""Table I: perfect perception."""

TABLE_II_LIDAR: dict[str, tuple[_Cells, _Cells]] = {
    "lidar-nopred": ((0.963, 1.401, 21.32, None), (0.996, 1.459, 22.07, None)),
    "lidar-linear": ((0.971, 1.567, 21.09, None), (0.996, 1.668, 21.39, None)),
    "group-nopred": ((0.957, 1.579, 23.07, 0.193), (0.998, 1.689, 24.35, 0.145)),
    "group-linear": ((0.976, 1.705, 23.12, 1.397), (0.998, 1.840, 23.69, 1.097)),
    "group-conv": ((0.975, 1.680, 23.54, 1.766), (0.993, 1.829, 24.03, 1.343)),
    "edge-mpc": ((0.928, 1.629, 23.85, 0.131), (0.996, 1.762, 23.61, 0.115)),
}
"""Table II: LiDAR perception."""

PAPER_COLUMNS: tuple[str, ...] = (
    "table", "planner", "mode", "perception", "SR", "MinD_m", "PL_m", "time_s", "time_below",
)
METRIC_COLUMNS: tuple[str, ...] = ("SR", "MinD_m", "PL_m", "time_s")
TIME_FLOOR_S = 0.001


def paper_table() -> pd.DataFrame:
    """Tables I and II as one long DataFrame with columns :data:`PAPER_COLUMNS`."""
    rows = []
    for table, perception, data in (
        ("I", "perfect", TABLE_I_PERFECT),
        ("II", "lidar", TABLE_II_LIDAR),
    ):
        for planner, cells in data.items():
            for mode, (sr, mind, pl, t) in zip(("offline", "online"), cells, strict=True):
                rows.append(
                    {
                        "table": table,
                        "planner": planner,
                        "mode": mode,
                        "perception": perception,
                        "SR": sr,
                        "MinD_m": mind,
                        "PL_m": pl,
                        "time_s": TIME_FLOOR_S if t is None else t,
                        "time_below": t is None,
                    }
                )
    return pd.DataFrame(rows, columns=list(PAPER_COLUMNS))


def compare_to_paper(summary_df: pd.DataFrame) -> pd.DataFrame:
    """Our summary beside the paper's numbers for the same planner and setting.

    Parameters
    ----------
    summary_df : :func:`analysis.summary.summary_table` output (``planner, mode, perception,
        SR, MinD_m, PL_m, time_s``, ...).

    Returns
    -------
    One row per setting of ``summary_df`` (order kept): ``planner, mode, perception,
    n_trials`` (when present), then for each metric ``<m>_ours``, ``<m>_paper`` and
    ``<m>_diff`` (ours - paper), and ``in_paper`` (False for settings the paper did not run;
    their paper columns are NaN), and ``time_below`` (the paper printed "<0.001").
    """
    keys = ["planner", "mode", "perception"]
    missing = sorted({*keys, *METRIC_COLUMNS} - set(summary_df.columns))
    if missing:
        raise ValueError(f"summary lacks columns: {', '.join(missing)}")
    ours = summary_df[[*keys, *(["n_trials"] if "n_trials" in summary_df else []),
                       *METRIC_COLUMNS]].copy()
    paper = paper_table().drop(columns=["table"])
    merged = ours.merge(paper, on=keys, how="left", suffixes=("_ours", "_paper"),
                        indicator=True)
    out = merged[[*keys, *(["n_trials"] if "n_trials" in ours else [])]].copy()
    for m in METRIC_COLUMNS:
        out[f"{m}_ours"] = merged[f"{m}_ours"]
        out[f"{m}_paper"] = merged[f"{m}_paper"]
        out[f"{m}_diff"] = merged[f"{m}_ours"] - merged[f"{m}_paper"]
    out["in_paper"] = merged["_merge"].eq("both").to_numpy()
    out["time_below"] = merged["time_below"].fillna(False).astype(bool).to_numpy()
    return out.reset_index(drop=True)
