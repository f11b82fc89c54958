"""Paired comparisons of two conditions: TOST equivalence, bootstrap CIs, the MinD ratio.

In the benchmark a *subject* is one trial in one setting (``TRIAL_KEY``): every planner runs
the same trials, so two planners' values on a trial form a pair.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.weightstats import ttost_paired

from analysis.errors import AnalysisError
from analysis.summary import METRICS, SCENARIO

TRIAL_KEY: tuple[str, ...] = ("mode", "perception", "scene", "task", "trial_id")
"""The columns that identify one trial in one setting (the pairing subject of the benchmark)."""

PAPER_MARGINS: dict[str, float] = {"MinD_m": 0.2, "PL_m": 2.0, "SR": 0.03}
"""The paper's equivalence margins per summary metric (MinD and PL in m, SR as a fraction).
The per-trial column each one tests is :data:`analysis.summary.METRICS` of its name."""

TOST_COLUMNS: tuple[str, ...] = (
    "dv", "a", "b", "n", "mean_a", "mean_b", "mean_diff", "sd_diff", "low", "upp",
    "t_low", "p_low", "t_upp", "p_upp", "df", "p_tost", "equivalent",
)
BOOT_COLUMNS: tuple[str, ...] = ("dv", "a", "b", "n", "mean_diff", "ci_low", "ci_high",
                                 "confidence")
RATIO_COLUMNS: tuple[str, ...] = (
    "mode", "perception", "group", "ped", "n", "mind_group_m", "mind_ped_m", "ratio",
    "ci_low", "ci_high", "more_pct",
)


def _as_list(cols: str | Sequence[str]) -> list[str]:
    return [cols] if isinstance(cols, str) else list(cols)


def paired_values(
    data: pd.DataFrame, *, dv: str, within: str, subject: str | Sequence[str], a: str, b: str,
    extra: Sequence[str] = (),
) -> pd.DataFrame:
    """The subjects observed under both ``a`` and ``b``, one row each.

    Parameters
    ----------
    data : long table, one row per subject x condition.
    dv : the value column; within : the condition column; subject : the pairing column(s).
    a, b : the two conditions (values of ``within``).
    extra : subject-level columns to carry along (taken from the ``a`` rows).

    Returns
    -------
    DataFrame with the subject columns, ``extra``, ``x_a``, ``x_b`` and ``diff`` (= x_a - x_b),
    in the order of ``a``'s rows; pairs where either value is NaN are left out.

    Raises
    ------
    AnalysisError : a column is missing, or a subject has two rows for one condition.
    """
    keys = _as_list(subject)
    missing = sorted({dv, within, *keys, *extra} - set(data.columns))
    if missing:
        raise AnalysisError(f"table lacks columns: {', '.join(missing)}")
    sides = []
    for cond, name in ((a, "x_a"), (b, "x_b")):
        part = data.loc[data[within] == cond, [*keys, *extra, dv]]
        if part.duplicated(keys).any():
            raise AnalysisError(f"{within}={cond!r}: a subject ({', '.join(keys)}) appears twice")
        sides.append(part.rename(columns={dv: name}))
    merged = sides[0].merge(sides[1].drop(columns=list(extra)), on=keys, how="inner")
    merged["x_a"] = merged["x_a"].astype(float)
    merged["x_b"] = merged["x_b"].astype(float)
    merged = merged.dropna(subset=["x_a", "x_b"]).reset_index(drop=True)
    merged["diff"] = merged["x_a"] - merged["x_b"]
    return merged


def tost_paired(
    data: pd.DataFrame, *, dv: str, within: str, subject: str | Sequence[str], a: str, b: str,
    margin: float, alpha: float = 0.05,
) -> pd.DataFrame:
    """Paired TOST equivalence of ``a`` and ``b`` within +-``margin`` (statsmodels).

    H0: mean(x_a - x_b) <= -margin or >= +margin; H1: it lies inside. ``p_tost`` is the larger
    of the two one-sided p-values; ``equivalent`` is ``p_tost < alpha`` (equivalently, the
    (1 - 2 alpha) CI of the mean difference lies inside the margins).

    When every difference is the same (zero spread, e.g. SR when both planners succeed on
    every trial) the t statistics are infinite: each one-sided p is 0 when the mean lies on
    the inner side of its margin and 1 otherwise (``t_*`` are +-inf).

    Returns
    -------
    One row, columns :data:`TOST_COLUMNS`; fewer than 2 pairs give NaN p-values.
    """
    if not margin > 0:
        raise AnalysisError(f"margin must be > 0, got {margin}")
    pairs = paired_values(data, dv=dv, within=within, subject=subject, a=a, b=b)
    n = len(pairs)
    d = pairs["diff"].to_numpy()
    row: dict[str, Any] = {
        "dv": dv, "a": a, "b": b, "n": n,
        "mean_a": float(pairs["x_a"].mean()) if n else np.nan,
        "mean_b": float(pairs["x_b"].mean()) if n else np.nan,
        "mean_diff": float(d.mean()) if n else np.nan,
        "sd_diff": float(d.std(ddof=1)) if n > 1 else np.nan,
        "low": -margin, "upp": margin, "df": float(n - 1),
    }
    if n < 2:
        row.update(t_low=np.nan, p_low=np.nan, t_upp=np.nan, p_upp=np.nan, p_tost=np.nan)
    elif np.ptp(d) == 0:
        m = float(d[0])
        row.update(t_low=np.inf if m > -margin else -np.inf, p_low=0.0 if m > -margin else 1.0,
                   t_upp=-np.inf if m < margin else np.inf, p_upp=0.0 if m < margin else 1.0)
        row["p_tost"] = max(row["p_low"], row["p_upp"])
    else:
        p, (t1, p1, _df1), (t2, p2, _df2) = ttost_paired(
            pairs["x_a"].to_numpy(), pairs["x_b"].to_numpy(), -margin, margin)
        row.update(t_low=float(t1), p_low=float(p1), t_upp=float(t2), p_upp=float(p2),
                   p_tost=float(p))
    row["equivalent"] = bool(np.isfinite(row["p_tost"]) and row["p_tost"] < alpha)
    return pd.DataFrame([row], columns=list(TOST_COLUMNS))


def _bootstrap_ci(
    arrays: tuple[np.ndarray, ...], statistic: Callable[..., Any], *, rng: np.random.Generator,
    n_resamples: int, confidence: float,
) -> tuple[float, float]:
    """BCa CI of ``statistic`` over paired resamples of ``arrays`` (degenerate data: a point)."""
    if len(arrays[0]) < 2:
        return np.nan, np.nan
    if all(np.ptp(x) == 0 for x in arrays):
        value = float(statistic(*arrays))
        return value, value
    res = sps.bootstrap(arrays, statistic, paired=True, vectorized=False, rng=rng,
                        n_resamples=n_resamples, confidence_level=confidence, method="BCa")
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def bootstrap_mean_diff(
    data: pd.DataFrame, *, dv: str, within: str, subject: str | Sequence[str], a: str, b: str,
    rng: np.random.Generator, n_resamples: int = 9999, confidence: float = 0.95,
) -> pd.DataFrame:
    """Mean paired difference ``x_a - x_b`` with a BCa bootstrap CI (``scipy.stats.bootstrap``,
    subjects resampled with replacement; ``rng`` makes it reproducible).

    Returns one row, columns :data:`BOOT_COLUMNS`; with all differences equal the CI is that
    value; with fewer than 2 pairs it is NaN.
    """
    pairs = paired_values(data, dv=dv, within=within, subject=subject, a=a, b=b)
    d = pairs["diff"].to_numpy()
    lo, hi = _bootstrap_ci((d,), np.mean, rng=rng, n_resamples=n_resamples,
                           confidence=confidence)
    row = {"dv": dv, "a": a, "b": b, "n": len(d), "mean_diff": float(d.mean()) if len(d) else
           np.nan, "ci_low": lo, "ci_high": hi, "confidence": confidence}
    return pd.DataFrame([row], columns=list(BOOT_COLUMNS))


# --------------------------------------------------------------------------- the benchmark
def _stages(name: str) -> dict[str, str]:
    from planners.registry import PLANNERS

    spec = PLANNERS.get(name)
    return {} if spec is None else spec.stage_names()


def group_planners(names: Sequence[str]) -> list[str]:
    """Those of ``names`` that plan around group spaces: grouping ``nested-dbscan`` (the
    hulls, group-conv's ``hull-conv``, edge-MPC's ``edge`` and the variant ``edge-pure``)."""
    return [n for n in names if _stages(n).get("grouping") == "nested-dbscan"]


def pedestrian_planners(names: Sequence[str]) -> list[str]:
    """Those of ``names`` that plan around each pedestrian's egg: no grouping and a ``ped``
    representation (``ped``, the variant ``ped-boundary``)."""
    return [n for n in names if _stages(n).get("grouping") == "none"
            and _stages(n).get("representation", "").startswith("ped")]


def _weighted_ratio(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum(w * a) / np.sum(w * b))


def mind_ratio(
    trials: pd.DataFrame, *, rng: np.random.Generator, dv: str | None = None,
    n_resamples: int = 9999, confidence: float = 0.95,
) -> pd.DataFrame:
    """MinD of each group method over that of each pedestrian method, per setting.

    Each MinD is the paper's summary (mean over scenarios of the per-scenario means) on the
    trials both planners ran; the CI resamples those trials in pairs (BCa, each trial keeping
    its scenario weight). ``dv`` defaults to the summary's MinD column
    (``analysis.summary.METRICS["MinD_m"]``).

    Returns
    -------
    Columns :data:`RATIO_COLUMNS`: ``ratio`` = MinD_group / MinD_ped, ``more_pct`` =
    100 (ratio - 1); one row per (mode, perception, group method, pedestrian method) present.
    """
    dv = dv or METRICS["MinD_m"]
    rows = []
    for (mode, perception), part in trials.groupby(["mode", "perception"], sort=False):
        present = list(dict.fromkeys(part["planner"]))
        for g in group_planners(present):
            for p in pedestrian_planners(present):
                pairs = paired_values(part, dv=dv, within="planner", subject=list(TRIAL_KEY),
                                      a=g, b=p)
                if pairs.empty:
                    continue
                size = pairs.groupby(list(SCENARIO))["diff"].transform("size").to_numpy()
                w = 1.0 / (size * pairs.groupby(list(SCENARIO)).ngroups)
                xa, xb = pairs["x_a"].to_numpy(), pairs["x_b"].to_numpy()
                ratio = _weighted_ratio(xa, xb, w)
                lo, hi = _bootstrap_ci((xa, xb, w), _weighted_ratio, rng=rng,
                                       n_resamples=n_resamples, confidence=confidence)
                rows.append({"mode": mode, "perception": perception, "group": g, "ped": p,
                             "n": len(pairs), "mind_group_m": float(np.sum(w * xa)),
                             "mind_ped_m": float(np.sum(w * xb)), "ratio": ratio,
                             "ci_low": lo, "ci_high": hi, "more_pct": 100.0 * (ratio - 1.0)})
    return pd.DataFrame(rows, columns=list(RATIO_COLUMNS))


def equivalence_table(
    trials: pd.DataFrame, *, reference: str, others: Sequence[str], rng: np.random.Generator,
    margins: dict[str, float] | None = None, alpha: float = 0.05, n_resamples: int = 9999,
) -> pd.DataFrame:
    """TOST and bootstrap CI of ``reference`` against each of ``others``, per setting and metric.

    Parameters
    ----------
    trials : the benchmark's per-trial table (``trials.parquet``).
    reference : e.g. ``edge-mpc``; others : e.g. the group methods present.
    margins : summary metric -> margin (default :data:`PAPER_MARGINS`); the per-trial column
        of each is ``analysis.summary.METRICS[metric]``.

    Returns
    -------
    Columns ``mode, perception, metric`` + :data:`TOST_COLUMNS` + ``ci_low, ci_high`` (95 %
    bootstrap CI of the mean difference reference - other).
    """
    margins = margins or PAPER_MARGINS
    rows = []
    for (mode, perception), part in trials.groupby(["mode", "perception"], sort=False):
        present = set(part["planner"])
        if reference not in present:
            continue
        for other in others:
            if other == reference or other not in present:
                continue
            for metric, margin in margins.items():
                col = METRICS[metric]
                kw: dict[str, Any] = dict(dv=col, within="planner", subject=list(TRIAL_KEY),
                                          a=reference, b=other)
                t = tost_paired(part, margin=margin, alpha=alpha, **kw).iloc[0].to_dict()
                ci = bootstrap_mean_diff(part, rng=rng, n_resamples=n_resamples, **kw).iloc[0]
                rows.append({"mode": mode, "perception": perception, "metric": metric, **t,
                             "ci_low": ci["ci_low"], "ci_high": ci["ci_high"]})
    return pd.DataFrame(rows, columns=["mode", "perception", "metric", *TOST_COLUMNS,
                                       "ci_low", "ci_high"])
