"""Statistics against published or hand-derived cases (the source of each is in a comment)."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.errors import AnalysisError
from analysis.stats import (
    bootstrap_mean_diff,
    holm,
    median_iqr,
    mind_ratio,
    rank_biserial,
    tost_paired,
    wilcoxon_family,
    wilcoxon_paired,
)
from analysis.summary import METRICS

# Darwin's Zea mays data: height differences (eighths of an inch) of 15 cross- vs
# self-fertilised pairs, R. A. Fisher, The Design of Experiments (1935), section 17; the same
# example is in scipy.stats.wilcoxon's documentation (W = 24, two-sided exact p = 0.0413).
DARWIN = np.array([6, 8, 14, 16, 23, 24, 28, 29, 41, -48, 49, 56, 60, -67, 75], float)


def _long(diff: np.ndarray, base: np.ndarray | None = None) -> pd.DataFrame:
    """Long table of two conditions a, b with x_a - x_b = diff, one subject per pair."""
    n = len(diff)
    b = np.full(n, 10.0) if base is None else base
    return pd.DataFrame({
        "subject": np.tile(np.arange(n), 2),
        "cond": ["a"] * n + ["b"] * n,
        "value": np.concatenate([b + diff, b]),
    })


def _enumerated_p(ranks: np.ndarray, w_obs: float) -> float:
    """P(min(T+, T-) <= w_obs) over all 2^n equally likely sign patterns, by enumeration."""
    total = ranks.sum()
    hits = 0
    count = 0
    for signs in itertools.product((0, 1), repeat=len(ranks)):
        t_plus = float(np.dot(signs, ranks))
        hits += min(t_plus, total - t_plus) <= w_obs + 1e-9
        count += 1
    return hits / count


# --------------------------------------------------------------------------- Wilcoxon
def test_wilcoxon_darwin_statistic_and_exact_p() -> None:
    res = wilcoxon_paired(_long(DARWIN), dv="value", within="cond", subject="subject",
                          a="a", b="b").iloc[0]
    # ranks of |d|: 48 is the 10th, 67 the 14th smallest, so T- = 10 + 14 = 24, T+ = 120 - 24
    assert res["T_minus"] == 24 and res["T_plus"] == 96 and res["W"] == 24
    assert res["method"] == "exact" and not res["ties"]
    # the exact p by enumerating the 2^15 sign patterns of ranks 1..15 (hand-derivable count:
    # 1352 of 32768 patterns have min(T+, T-) <= 24)
    p = _enumerated_p(np.arange(1, 16, dtype=float), 24)
    assert p == pytest.approx(1352 / 32768)
    assert res["p"] == pytest.approx(p, abs=1e-12)
    assert res["p"] == pytest.approx(0.041259765625)  # scipy docs / Fisher's example


def test_wilcoxon_ties_and_zeros_exact_conditional() -> None:
    # Likert differences 1, 1, 2, -1, 3, 0: the zero is dropped; |d| = 1, 1, 1, 2, 3 get
    # mid-ranks 2, 2, 2, 4, 5; T- = 2. Of the 32 sign patterns, T- <= 2 in 4 (none negative,
    # or one of the three rank-2s) and T+ <= 2 in 4: p = 8 / 32 = 0.25.
    d = np.array([1, 1, 2, -1, 3, 0], float)
    res = wilcoxon_paired(_long(d), dv="value", within="cond", subject="subject",
                          a="a", b="b").iloc[0]
    assert res["n"] == 6 and res["n_zero"] == 1 and res["n_nonzero"] == 5 and res["ties"]
    assert res["T_minus"] == 2 and res["T_plus"] == 13
    assert res["method"] == "exact-conditional"
    assert res["p"] == pytest.approx(0.25)
    assert res["p"] == pytest.approx(_enumerated_p(np.array([2, 2, 2, 4, 5.0]), 2))


def test_wilcoxon_all_zero_differences() -> None:
    res = wilcoxon_paired(_long(np.zeros(6)), dv="value", within="cond", subject="subject",
                          a="a", b="b").iloc[0]
    assert res["method"] == "none" and np.isnan(res["p"]) and np.isnan(res["r_rb"])


def test_wilcoxon_six_positive_pairs_smallest_p() -> None:
    # n = 6 all positive and distinct: only 2 of 64 patterns are as extreme, p = 1/32
    res = wilcoxon_paired(_long(np.arange(1, 7, dtype=float)), dv="value", within="cond",
                          subject="subject", a="a", b="b").iloc[0]
    assert res["p"] == pytest.approx(2 / 64) and res["r_rb"] == 1.0


# --------------------------------------------------------------------------- rank-biserial
def test_rank_biserial_hand_cases() -> None:
    # Kerby (2014), "The simple difference formula", Comprehensive Psychology 3:11.IT.3.1:
    # r = (T+ - T-) / (T+ + T-). d = 1, 2, 3, -4: T+ = 6, T- = 4, r = 2 / 10.
    assert rank_biserial(np.array([1, 2, 3, -4.0])) == pytest.approx(0.2)
    # Darwin: T+ = 96, T- = 24, r = 72 / 120
    assert rank_biserial(DARWIN) == pytest.approx(0.6)
    # zeros are dropped; all negative gives -1
    assert rank_biserial(np.array([0, -1, -2.0])) == -1.0


# --------------------------------------------------------------------------- Holm
def test_holm_wikipedia_family() -> None:
    # Wikipedia, "Holm-Bonferroni method", example: p = 0.01, 0.04, 0.03, 0.005 (m = 4).
    # Sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 -> max(0.06, 0.04).
    adj = holm([0.01, 0.04, 0.03, 0.005])
    assert adj == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert list(adj < 0.05) == [True, False, False, True]  # H1 and H4 rejected, as there
    # NaN entries are not part of the family
    out = holm([0.01, float("nan"), 0.04])
    assert np.isnan(out[1]) and out[[0, 2]] == pytest.approx([0.02, 0.04])


def test_wilcoxon_family_applies_holm_over_groups() -> None:
    a = _long(DARWIN).assign(item="x")
    b = _long(np.array([1, 1, 2, -1, 3, 0], float)).assign(item="y")
    fam = wilcoxon_family(pd.concat([a, b]), dv="value", within="cond", subject="subject",
                          a="a", b="b", by=["item"])
    assert list(fam["item"]) == ["x", "y"]
    p = fam["p"].to_numpy()
    # two tests: the smaller p doubles, the larger is max(itself, the smaller's adjusted)
    assert fam["p_holm"].to_numpy() == pytest.approx([2 * p[0], max(p[1], 2 * p[0])])


# --------------------------------------------------------------------------- medians
def test_median_iqr_type7() -> None:
    # R: quantile(c(1, 2, 3, 4), c(.25, .5, .75)) -> 1.75 2.50 3.25 (type 7, the default)
    df = pd.DataFrame({"g": ["k"] * 4, "v": [4, 1, 3, 2]})
    row = median_iqr(df, dv="v", by=["g"]).iloc[0]
    assert (row["median"], row["q1"], row["q3"], row["iqr"]) == (2.5, 1.75, 3.25, 1.5)


# --------------------------------------------------------------------------- TOST
def test_tost_matches_the_t_distribution() -> None:
    d = np.array([0.05, 0.10, -0.02, 0.08, 0.12, 0.01, 0.04, 0.09])
    res = tost_paired(_long(d, np.linspace(1, 2, 8)), dv="value", within="cond",
                      subject="subject", a="a", b="b", margin=0.2).iloc[0]
    n, m, sd = len(d), d.mean(), d.std(ddof=1)
    se = sd / np.sqrt(n)
    t_low, t_upp = (m + 0.2) / se, (m - 0.2) / se  # H0: mean <= -0.2 / H0: mean >= +0.2
    p_low, p_upp = sps.t.sf(t_low, n - 1), sps.t.cdf(t_upp, n - 1)
    assert res["t_low"] == pytest.approx(t_low) and res["t_upp"] == pytest.approx(t_upp)
    assert res["p_low"] == pytest.approx(p_low) and res["p_upp"] == pytest.approx(p_upp)
    assert res["p_tost"] == pytest.approx(max(p_low, p_upp))
    assert res["equivalent"] and res["mean_diff"] == pytest.approx(m)
    # the same differences are not equivalent within +-0.05 (the mean is 0.059)
    res2 = tost_paired(_long(d), dv="value", within="cond", subject="subject", a="a", b="b",
                       margin=0.05).iloc[0]
    assert not res2["equivalent"] and res2["p_tost"] > 0.5


def test_tost_zero_spread() -> None:
    same = tost_paired(_long(np.zeros(10)), dv="value", within="cond", subject="subject",
                       a="a", b="b", margin=0.03).iloc[0]
    assert same["p_tost"] == 0.0 and same["equivalent"]
    off = tost_paired(_long(np.ones(10)), dv="value", within="cond", subject="subject",
                      a="a", b="b", margin=0.03).iloc[0]
    assert off["p_tost"] == 1.0 and not off["equivalent"]


def test_pairing_errors_name_the_problem() -> None:
    df = _long(np.ones(3))
    with pytest.raises(AnalysisError, match="lacks columns: nope"):
        tost_paired(df, dv="nope", within="cond", subject="subject", a="a", b="b", margin=1)
    with pytest.raises(AnalysisError, match="appears twice"):
        tost_paired(pd.concat([df, df]), dv="value", within="cond", subject="subject",
                    a="a", b="b", margin=1)


# --------------------------------------------------------------------------- bootstrap
def test_bootstrap_ci_close_to_t_interval_and_seeded() -> None:
    rng = np.random.default_rng(1)
    d = rng.normal(0.3, 1.0, 400)
    df = _long(d)
    kw = dict(dv="value", within="cond", subject="subject", a="a", b="b", n_resamples=4000)
    r1 = bootstrap_mean_diff(df, rng=np.random.default_rng(5), **kw).iloc[0]
    r2 = bootstrap_mean_diff(df, rng=np.random.default_rng(5), **kw).iloc[0]
    assert (r1["ci_low"], r1["ci_high"]) == (r2["ci_low"], r2["ci_high"])
    half = sps.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    assert r1["ci_low"] < d.mean() < r1["ci_high"]
    assert (r1["ci_high"] - r1["ci_low"]) / 2 == pytest.approx(half, rel=0.1)
    flat = bootstrap_mean_diff(_long(np.full(5, 0.5)), rng=np.random.default_rng(0),
                               **kw).iloc[0]
    assert (flat["ci_low"], flat["ci_high"]) == (0.5, 0.5)


# --------------------------------------------------------------------------- MinD ratio
def test_mind_ratio_weights_scenarios_like_the_summary() -> None:
    col = METRICS["MinD_m"]
    rows = []
    # eth/flow: 1 trial, eth/cross: 3 trials; group MinD 2 | 1 1 1, ped MinD 1 | 1 .5 .5
    for planner, values in (("group-linear", [2.0, 1.0, 1.0, 1.0]),
                            ("ped-linear", [1.0, 1.0, 0.5, 0.5])):
        for i, (task, v) in enumerate(zip(["flow", "cross", "cross", "cross"], values,
                                          strict=True)):
            rows.append({"planner": planner, "mode": "offline", "perception": "perfect",
                         "scene": "eth", "task": task, "trial_id": i, col: v})
    out = mind_ratio(pd.DataFrame(rows), rng=np.random.default_rng(0), n_resamples=500)
    row = out.iloc[0]
    # group: (2 + 1) / 2 = 1.5; ped: (1 + 2/3) / 2 = 5/6; ratio 1.8 (80 % more)
    assert (row["group"], row["ped"]) == ("group-linear", "ped-linear")
    assert row["mind_group_m"] == pytest.approx(1.5)
    assert row["mind_ped_m"] == pytest.approx(5 / 6)
    assert row["ratio"] == pytest.approx(1.8) and row["more_pct"] == pytest.approx(80.0)
    assert row["ci_low"] <= row["ratio"] <= row["ci_high"]


# --------------------------------------------------------------------------- boundaries
def test_wilcoxon_one_tied_pair_is_exact_conditional() -> None:
    # d = 1, 1, 2, 3, -4, 5, 6: one tied pair, |d| mid-ranks 1.5, 1.5, 3, 4, 5, 6, 7, T- = 5,
    # T+ = 23, E[T+] = 14. Of the 2^7 = 128 sign patterns of these mid-ranks, 18 have
    # |T+ - 14| >= 9, so the conditional exact p = 18 / 128 = 0.140625. scipy's tie-free
    # exact distribution (ranks 1..7) gives 20 / 128 = 0.15625 here without a warning.
    d = np.array([1, 1, 2, 3, -4, 5, 6], float)
    res = wilcoxon_paired(_long(d), dv="value", within="cond", subject="subject",
                          a="a", b="b").iloc[0]
    assert res["ties"] and res["T_minus"] == 5 and res["T_plus"] == 23
    mid = np.array([1.5, 1.5, 3, 4, 5, 6, 7])
    hits = sum(abs(float(np.dot(s, mid)) - 14) >= 9
               for s in itertools.product((0, 1), repeat=7))
    assert hits == 18
    assert res["method"] == "exact-conditional"
    assert res["p"] == pytest.approx(hits / 128, abs=1e-12) == 0.140625
    assert sps.wilcoxon(d, method="exact").pvalue == pytest.approx(20 / 128)  # the trap


def test_tost_p_between_alpha_and_twice_alpha_is_not_equivalent() -> None:
    # the differences of test_tost_matches_the_t_distribution (mean 0.05875, se 0.01684):
    # within +-0.085 the upper one-sided p is t_7.cdf((0.05875 - 0.085) / se) = 0.0815, in
    # (alpha, 2 alpha); the 90 % CI of the mean reaches 0.0907 > 0.085: not equivalent
    d = np.array([0.05, 0.10, -0.02, 0.08, 0.12, 0.01, 0.04, 0.09])
    res = tost_paired(_long(d), dv="value", within="cond", subject="subject", a="a", b="b",
                      margin=0.085, alpha=0.05).iloc[0]
    n, m = len(d), d.mean()
    se = d.std(ddof=1) / np.sqrt(n)
    p_upp = sps.t.cdf((m - 0.085) / se, n - 1)
    assert 0.05 < p_upp < 0.10 and res["p_tost"] == pytest.approx(p_upp)
    assert m + sps.t.ppf(0.95, n - 1) * se > 0.085  # the (1 - 2 alpha) CI leaves the margin
    assert not res["equivalent"]
    # at alpha = 0.10 the same p is equivalent
    assert tost_paired(_long(d), dv="value", within="cond", subject="subject", a="a", b="b",
                       margin=0.085, alpha=0.10).iloc[0]["equivalent"]


@pytest.mark.parametrize("mean", [0.25, -0.25])
def test_tost_zero_spread_on_the_margin_is_not_equivalent(mean: float) -> None:
    # every difference exactly +-margin (0.25 is exact in binary): H0 (|mean| >= margin)
    # holds, so p_tost = 1 and not equivalent; a hair inside the margin is equivalent
    kw = dict(dv="value", within="cond", subject="subject", a="a", b="b")
    on = tost_paired(_long(np.full(6, mean)), margin=0.25, **kw).iloc[0]
    assert on["mean_diff"] == mean and on["p_tost"] == 1.0 and not on["equivalent"]
    inside = tost_paired(_long(np.full(6, mean)), margin=0.25 + 2**-10, **kw).iloc[0]
    assert inside["p_tost"] == 0.0 and inside["equivalent"]
