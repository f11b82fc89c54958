"""Rank statistics of paired ratings: Wilcoxon signed-rank, rank-biserial, Holm, medians/IQR.

Small samples (6 participants) are the normal case, so p-values are exact:

- no ties and no zero differences: scipy's exact null distribution of the signed-rank sum
  (``method="exact"``);
- zero differences are dropped before ranking (``zero_method="wilcox"``, as R's
  ``wilcox.test``); ``n_zero`` says how many;
- tied absolute differences get mid-ranks, and the exact null distribution is then the
  *conditional* one: all 2^n sign flips of those mid-ranks enumerated
  (``scipy.stats.PermutationMethod(n_resamples=inf)``), ``method = "exact-conditional"``;
- more non-zero differences than that (50 without ties, :data:`EXACT_MAX_N` with ties): the
  normal approximation (``method = "asymptotic"``, with continuity correction).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from analysis.errors import AnalysisError
from analysis.stats.paired import paired_values

EXACT_MAX_N = 16
"""With tied |d|, up to this many non-zero differences the sign flips are all enumerated
(2^16); without ties scipy's exact distribution is used up to 50 (its own limit)."""


WILCOXON_COLUMNS: tuple[str, ...] = (
    "a", "b", "n", "n_zero", "n_nonzero", "ties", "median_a", "median_b", "median_diff",
    "T_plus", "T_minus", "W", "p", "method", "r_rb",
)
IQR_COLUMNS: tuple[str, ...] = ("n", "median", "q1", "q3", "iqr")


def rank_biserial(diff: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation of paired differences (Kerby 2014).

    ``(T+ - T-) / (T+ + T-)`` with ``T+`` / ``T-`` the sums of the mid-ranks of ``|d|`` of the
    positive / negative differences, zeros dropped; in [-1, 1], +1 when every non-zero
    difference is positive. NaN when no difference is non-zero.
    """
    d = np.asarray(diff, float)
    d = d[d != 0]
    if d.size == 0:
        return float("nan")
    ranks = sps.rankdata(np.abs(d))
    t_plus, t_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((t_plus - t_minus) / (t_plus + t_minus))


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm-adjusted p-values (statsmodels ``multipletests(method="holm")``), same order;
    NaN entries stay NaN and are not counted in the family."""
    p = np.asarray(pvalues, float)
    out = np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = multipletests(p[ok], method="holm")[1]
    return out


def wilcoxon_method(nonzero: np.ndarray, *, max_enumerate: int = EXACT_MAX_N,
                    rng: np.random.Generator | None = None,
                    n_resamples: int = 4000) -> tuple[Any, str]:
    """The scipy ``method`` for the non-zero differences and its label (module doc).

    With ties and more than ``max_enumerate`` differences: a Monte Carlo sign-flip p-value
    (``n_resamples`` flips from ``rng``, label ``monte-carlo``) when ``rng`` is given, else
    the normal approximation.
    """
    n = int(nonzero.size)
    ties = len(np.unique(np.abs(nonzero))) < n
    if not ties:
        return ("exact", "exact") if n <= 50 else ("asymptotic", "asymptotic")
    if n <= max_enumerate:
        return sps.PermutationMethod(n_resamples=np.inf), "exact-conditional"
    if rng is not None:
        return sps.PermutationMethod(n_resamples=n_resamples, rng=rng), "monte-carlo"
    return "asymptotic", "asymptotic"


def wilcoxon_pvalue(nonzero: np.ndarray) -> tuple[Any, str]:
    """Two-sided signed-rank p-value of the non-zero differences ``nonzero`` and its method
    label (:func:`wilcoxon_method`): the one test of the study report and of the power
    simulation (:mod:`analysis.stats.power`).

    ``nonzero`` of shape ``(n,)`` (n >= 1) gives a float; shape ``(m, n)`` gives the ``(m,)``
    p-values of its rows in one scipy call (row by row the same values), when every row gets
    the same method (else :class:`AnalysisError`).
    """
    x = np.asarray(nonzero, float)
    rows = x.reshape(-1, x.shape[-1])
    labels = {wilcoxon_method(r)[1] for r in rows}
    if len(labels) != 1:
        raise AnalysisError(f"wilcoxon_pvalue: rows need one method, got {sorted(labels)}")
    method, label = wilcoxon_method(rows[0])
    res = sps.wilcoxon(x, zero_method="wilcox", method=method,
                       correction=label == "asymptotic", axis=-1)
    p = np.asarray(res.pvalue, float)
    return (float(p) if x.ndim == 1 else p), label


def wilcoxon_paired(
    data: pd.DataFrame, *, dv: str, within: str, subject: str | Sequence[str], a: str, b: str,
) -> pd.DataFrame:
    """Two-sided Wilcoxon signed-rank test of ``a`` vs ``b`` paired by ``subject`` (scipy).

    Returns
    -------
    One row, columns :data:`WILCOXON_COLUMNS`: ``n`` pairs, ``n_zero`` zero differences (left
    out), ``ties`` (tied non-zero |d|), medians of each side and of ``d = x_a - x_b``,
    ``T_plus`` / ``T_minus`` (mid-rank sums), ``W = min(T+, T-)``, ``p`` (see the module doc
    for ``method``), ``r_rb`` (:func:`rank_biserial`, positive when ``a`` is rated higher).
    With no non-zero difference ``p`` is NaN (``method = "none"``).
    """
    pairs = paired_values(data, dv=dv, within=within, subject=subject, a=a, b=b)
    d = pairs["diff"].to_numpy()
    nz = d[d != 0]
    ranks = sps.rankdata(np.abs(nz)) if nz.size else np.zeros(0)
    ties = bool(nz.size and len(np.unique(np.abs(nz))) < nz.size)
    row: dict[str, Any] = {
        "a": a, "b": b, "n": len(d), "n_zero": int((d == 0).sum()), "n_nonzero": int(nz.size),
        "ties": ties,
        "median_a": float(pairs["x_a"].median()) if len(d) else np.nan,
        "median_b": float(pairs["x_b"].median()) if len(d) else np.nan,
        "median_diff": float(np.median(d)) if len(d) else np.nan,
        "T_plus": float(ranks[nz > 0].sum()), "T_minus": float(ranks[nz < 0].sum()),
        "r_rb": rank_biserial(d),
    }
    row["W"] = min(row["T_plus"], row["T_minus"])
    if nz.size == 0:
        row.update(p=np.nan, method="none")
    else:
        p, label = wilcoxon_pvalue(nz)
        row.update(p=p, method=label)
    return pd.DataFrame([row], columns=list(WILCOXON_COLUMNS))


def wilcoxon_family(
    data: pd.DataFrame, *, dv: str, within: str, subject: str | Sequence[str], a: str, b: str,
    by: Sequence[str], alpha: float = 0.05,
) -> pd.DataFrame:
    """:func:`wilcoxon_paired` for each group of ``by`` (e.g. scenario x item), Holm-corrected
    over the whole family.

    Returns
    -------
    Columns ``by`` + :data:`WILCOXON_COLUMNS` + ``p_holm`` and ``reject`` (``p_holm < alpha``),
    one row per group in order of appearance.
    """
    parts = []
    for key, part in data.groupby(list(by), sort=False):
        res = wilcoxon_paired(part, dv=dv, within=within, subject=subject, a=a, b=b)
        for col, value in zip(by, key if isinstance(key, tuple) else (key,), strict=True):
            res.insert(list(by).index(col), col, value)
        parts.append(res)
    cols = [*by, *WILCOXON_COLUMNS, "p_holm", "reject"]
    if not parts:
        return pd.DataFrame(columns=cols)
    out = pd.concat(parts, ignore_index=True)
    out["p_holm"] = holm(out["p"].to_numpy(float))
    out["reject"] = out["p_holm"] < alpha
    return out[cols]


def median_iqr(data: pd.DataFrame, *, dv: str, by: Sequence[str]) -> pd.DataFrame:
    """Median and interquartile range of ``dv`` per group of ``by``.

    Quartiles are pandas' ``quantile`` (linear interpolation between order statistics, R's
    type 7). Returns columns ``by`` + :data:`IQR_COLUMNS`.
    """
    g = data.groupby(list(by), sort=False)[dv]
    out = pd.DataFrame({"n": g.count(), "median": g.median(), "q1": g.quantile(0.25),
                        "q3": g.quantile(0.75)})
    out["iqr"] = out["q3"] - out["q1"]
    return out.reset_index()[[*by, *IQR_COLUMNS]]
