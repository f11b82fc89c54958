"""Power by simulation (analysis.stats.power) against hand-derived cases and the report's test."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.errors import AnalysisError
from analysis.stats.power import (
    FAMILY,
    AssumedEffect,
    PilotDifferences,
    PowerOptions,
    SignedRankCache,
    holm_rows,
    plan_sample_size,
    power_curve,
)
from analysis.stats.ranks import holm, wilcoxon_paired
from tests.timing import load_factor, scaled_s


def _report_p(d: np.ndarray) -> float:
    """The study report's p for the differences ``d`` (wilcoxon_paired on a long table)."""
    n = len(d)
    df = pd.DataFrame({"who": [*range(n), *range(n)], "cond": ["a"] * n + ["b"] * n,
                       "x": np.concatenate([d, np.zeros(n)])})
    return float(wilcoxon_paired(df, dv="x", within="cond", subject="who", a="a", b="b")["p"][0])


def _pilot(rows: list[list[float]], tests: tuple[str, ...] | None = None) -> PilotDifferences:
    v = np.asarray(rows, float)
    names = tests or tuple(f"t{j}" for j in range(v.shape[1]))
    return PilotDifferences(v, names, tuple(f"P{i}" for i in range(v.shape[0])))


def test_cached_p_identical_to_the_report_test() -> None:
    # integer differences (ties, zeros) for n = 1..12 (exact-conditional and no-ties exact),
    # larger tied samples (normal approximation) and untied ones (scipy's exact, up to 50)
    rng = np.random.default_rng(3)
    cache = SignedRankCache()
    cases = [rng.integers(-3, 4, size=n).astype(float) for n in range(1, 13) for _ in range(8)]
    cases += [rng.integers(-4, 5, size=n).astype(float) for n in (17, 24, 40) for _ in range(5)]
    cases += [rng.normal(size=n) for n in (8, 30, 45)]
    for d in cases:
        expected = _report_p(d) if (d != 0).any() else np.nan
        got = cache.pvalue(d)
        assert (np.isnan(got) and np.isnan(expected)) or got == expected, d
    # batched (rows of one array) equals one at a time
    block = rng.integers(-2, 3, size=(200, 9)).astype(float)
    fresh = SignedRankCache()
    assert np.array_equal(cache.pvalues_of(block),
                          np.array([fresh.pvalue(r) for r in block]), equal_nan=True)


def test_null_distribution_equals_scipy_enumeration() -> None:
    # mid-ranks 1, 2.5, 2.5, 4, 6, 6, 6: all 2^7 sign flips by scipy.stats.permutation_test
    d = np.array([1.0, 2, 2, 3, 4, 4, 4])
    r = sps.rankdata(d)

    def t_plus(x: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.sum(np.where(x > 0, x, 0.0), axis=axis)

    res = sps.permutation_test((r,), t_plus, permutation_type="samples", n_resamples=np.inf,
                               vectorized=True)
    counts = SignedRankCache().null_distribution(tuple(int(2 * v) for v in sorted(r)))
    values, freq = np.unique(np.rint(2 * res.null_distribution).astype(int), return_counts=True)
    assert counts.sum() == 2**7
    assert np.array_equal(np.flatnonzero(counts), values)
    assert np.array_equal(counts[values], freq)


def test_all_plus_one_pilot_power_is_exact() -> None:
    # every difference +1: all ties, T- = 0, exact conditional two-sided p = 2 / 2^N, so one
    # test rejects at 0.05 exactly when 2/2^N < 0.05, i.e. N >= 6 (N = 5: 2/32 = 0.0625).
    # With Holm over 4 such tests: 4 * 2/2^N < 0.05 from N = 8 (N = 7: 8/128 = 0.0625).
    opt = PowerOptions(n_min=4, n_max=10, reps=50, n_boot=20, boot_reps=20, holm=False)
    one = plan_sample_size(_pilot([[1.0]] * 3), opt, np.random.default_rng(0))
    power = one.curve[one.curve["test"] == "t0"].set_index("n")["power"]
    assert power.to_dict() == {4: 0.0, 5: 0.0, 6: 1.0, 7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0}
    need = one.needed.set_index("test")
    assert need.loc["t0", "n_needed"] == 6
    # every bootstrap pilot is the same pilot: the interval of N is the single point 6
    assert need.loc["t0", ["boot_low", "boot_median", "boot_high"]].tolist() == [6, 6, 6]
    assert need.loc["t0", "boot_reached"] == 1.0
    four = plan_sample_size(_pilot([[1.0] * 4] * 3),
                            PowerOptions(n_min=4, n_max=10, reps=50, n_boot=0),
                            np.random.default_rng(0))
    assert four.needed.set_index("test").loc["t2", "n_needed"] == 8
    fam = four.curve[four.curve["test"] == FAMILY].set_index("n")["power"]
    assert fam[7] == 0.0 and fam[8] == 1.0


def test_null_pilot_rejects_at_the_exact_size() -> None:
    # pilot differences -1 and +1: draws are fair coin flips, every |d| tied, so the test is
    # the two-sided sign test; its exact size at N is P(binomtest p < alpha) under p = 1/2
    opt = PowerOptions(n_min=10, n_max=12, reps=4000, n_boot=0, holm=False)
    curve = power_curve(_pilot([[-1.0], [1.0]]), opt, np.random.default_rng(7))
    for row in curve[curve["test"] == "t0"].itertuples():
        size = sum(sps.binom.pmf(k, row.n, 0.5) for k in range(row.n + 1)
                   if sps.binomtest(k, row.n, 0.5).pvalue < opt.alpha)
        assert row.ci_low <= size <= row.ci_high, (row.n, size, row.power)
        assert size <= opt.alpha  # an exact test keeps its level


def test_holm_rows_equal_statsmodels() -> None:
    rng = np.random.default_rng(1)
    p = rng.uniform(size=(40, 5)) ** 3  # statsmodels collects garbage per call: few rows
    p[rng.uniform(size=p.shape) < 0.2] = np.nan
    p[:8, :3] = 1 / 32  # ties in a row
    assert np.array_equal(holm_rows(p), np.vstack([holm(r) for r in p]), equal_nan=True)


def test_same_seed_same_result_and_assumed_effect() -> None:
    pilot = _pilot([[2, 1], [1, 0], [1, -1], [3, 1], [-1, 1], [2, 0]])
    opt = PowerOptions(n_min=4, n_max=14, reps=200, n_boot=10, boot_reps=50)
    a = plan_sample_size(pilot, opt, np.random.default_rng(5))
    b = plan_sample_size(pilot, opt, np.random.default_rng(5))
    pd.testing.assert_frame_equal(a.curve, b.curve)
    pd.testing.assert_frame_equal(a.needed, b.needed)
    # an assumed effect where +1 is certain behaves as the all-+1 pilot
    sure = AssumedEffect(np.array([-1.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), ("h",))
    curve = power_curve(sure, PowerOptions(n_min=5, n_max=6, reps=30, holm=False),
                        np.random.default_rng(0))
    assert curve[curve["test"] == "h"]["power"].tolist() == [0.0, 1.0]
    with pytest.raises(AnalysisError, match="sum to 1"):
        AssumedEffect(np.array([0.0, 1.0]), np.array([0.5, 0.6]), ("h",))
    with pytest.raises(AnalysisError, match="alpha"):
        PowerOptions(alpha=1.5)


def test_a_whole_curve_takes_seconds() -> None:
    # a demo-like pilot (6 participants, 4 tests, ratings differences with ties): N = 4..40,
    # 2000 studies per N; the uncached exact-conditional test takes seconds per sample at n=16
    pilot = _pilot([[-2, 1, 2, 1], [-1, -1, -1, -2], [1, 0, 2, -1], [0, 1, -2, 0],
                    [1, 4, 0, 2], [1, 2, -1, 0]])
    factor = load_factor()
    t0 = time.perf_counter()
    res = plan_sample_size(pilot, PowerOptions(n_boot=0), np.random.default_rng(0))
    elapsed = time.perf_counter() - t0
    assert res.cache.lookups == 37 * 2000 * 4
    assert res.cache.computed < res.cache.lookups / 5  # most tests are cache hits
    # seconds unloaded: 60 s, scaled with the load measured here (tests/timing.py)
    factor = max(factor, load_factor())
    assert elapsed < scaled_s(0.0, slack_s=30.0, factor=factor), (elapsed, factor)
