"""Power and sample size of the study's paired Wilcoxon design, by simulation.

The field study compares two planners per scenario x rating item with a two-sided Wilcoxon
signed-rank test on the participants' paired differences ``d = x_a - x_b``, Holm-corrected over
the family (:func:`analysis.stats.ranks.wilcoxon_family`). This module estimates, for a study
of N participants, how often that analysis rejects:

1. a *sampler* gives N participants' differences for every test of the family: a pilot's own
   participants resampled with replacement (:class:`PilotDifferences`, each participant's
   whole difference vector at once, so correlations between items stay), or differences drawn
   from an assumed distribution (:class:`AssumedEffect`);
2. each simulated study is analysed with the study report's test
   (:func:`analysis.stats.ranks.wilcoxon_pvalue` and its method choice; zeros dropped), Holm
   over the family when asked (:func:`analysis.stats.ranks.holm`), rejecting where the
   (adjusted) p is below ``alpha`` as the report does;
3. power at N is the share of ``reps`` simulated studies that reject, with a Wilson 95 %
   Monte-Carlo interval (statsmodels ``proportion_confint``); the smallest N whose estimated
   power reaches ``target`` (80 %) is the N needed, and an outer bootstrap of the pilot's
   participants (the pilot is itself a sample) gives the distribution of that N.

Speed. The p-value of the signed-rank test depends only on the tie pattern of the non-zero
``|d|`` (their mid-ranks) and on the positive-rank sum ``T+``. :class:`SignedRankCache` keys
every p it computes by that pair, so each distinct case is tested once. With tied ``|d|`` and
at most :data:`~analysis.stats.ranks.EXACT_MAX_N` differences the report enumerates all 2^n
sign flips (``scipy.stats.PermutationMethod``); the cache instead builds that null distribution
of ``T+`` once per tie pattern, as counts by a convolution over the doubled mid-ranks (integer
arithmetic, the same counts the enumeration finds), and reads every p of that pattern from it
with scipy's own rule ``2 * min(P(T <= t), P(T >= t))``, clipped at 1. All other cases (no ties:
scipy's exact distribution; large n: the normal approximation) call the report's function on a
representative sample of the key. The tests check that both ways give identical p-values.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.proportion import proportion_confint

from analysis.errors import AnalysisError
from analysis.stats.ranks import wilcoxon_method, wilcoxon_pvalue

FAMILY = "any (family)"
"""The ``test`` label of the family-wise row: at least one test of the family rejects."""

POWER_COLUMNS: tuple[str, ...] = (
    "test", "n", "reps", "rejections", "power", "ci_low", "ci_high",
)
NEEDED_COLUMNS: tuple[str, ...] = (
    "test", "n_needed", "power_at_n", "n_boot", "boot_reached", "boot_low", "boot_median",
    "boot_high",
)


@dataclass(frozen=True)
class PowerOptions:
    """Settings of a power simulation.

    ``alpha``: level of each test (after Holm when ``holm``); N runs over ``n_min .. n_max``
    participants with ``reps`` simulated studies each; ``target``: the power whose N is
    reported; ``ci_level``: of the Monte-Carlo intervals; the outer bootstrap draws
    ``n_boot`` pilots (0: none) and estimates each one's N with ``boot_reps`` studies per N.
    """

    alpha: float = 0.05
    n_min: int = 4
    n_max: int = 40
    reps: int = 2000
    target: float = 0.8
    holm: bool = True
    ci_level: float = 0.95
    n_boot: int = 200
    boot_reps: int = 250

    def __post_init__(self) -> None:
        if not 0 < self.alpha < 1:
            raise AnalysisError(f"alpha must be in (0, 1), got {self.alpha}")
        if not 0 < self.target < 1:
            raise AnalysisError(f"target power must be in (0, 1), got {self.target}")
        if not 0 < self.ci_level < 1:
            raise AnalysisError(f"ci_level must be in (0, 1), got {self.ci_level}")
        if not 1 <= self.n_min <= self.n_max:
            raise AnalysisError(f"need 1 <= n_min <= n_max, got {self.n_min}, {self.n_max}")
        if self.reps < 1 or self.boot_reps < 1 or self.n_boot < 0:
            raise AnalysisError("reps and boot_reps must be >= 1 and n_boot >= 0")


# --------------------------------------------------------------------------- the cached test
@dataclass
class SignedRankCache:
    """p-values of the study report's Wilcoxon test, cached by (tie pattern, T+).

    ``null_counts`` holds, per tuple of doubled mid-ranks (ascending), the number of sign
    assignments giving each doubled ``T+`` (index); ``pvalues`` the p of each
    ``(doubled mid-ranks, doubled T+)`` key seen. ``computed`` counts the keys whose p was
    worked out, ``lookups`` all samples asked for.
    """

    null_counts: dict[tuple[int, ...], np.ndarray] = field(default_factory=dict)
    pvalues: dict[tuple[tuple[int, ...], int], float] = field(default_factory=dict)
    computed: int = 0
    lookups: int = 0

    def null_distribution(self, doubled_ranks: tuple[int, ...]) -> np.ndarray:
        """Counts ``c[t]`` of the 2^n sign assignments of the mid-ranks ``doubled_ranks / 2``
        whose doubled positive-rank sum is ``t`` (``t = 0 .. sum(doubled_ranks)``); int64."""
        counts = self.null_counts.get(doubled_ranks)
        if counts is None:
            counts = np.zeros(sum(doubled_ranks) + 1, np.int64)
            counts[0] = 1
            for w in doubled_ranks:
                shifted = counts.copy()
                shifted[w:] += counts[:counts.size - w]
                counts = shifted
            self.null_counts[doubled_ranks] = counts
        return counts

    def _conditional(self, doubled_ranks: tuple[int, ...], t2: int) -> float:
        """Exact conditional p from the cached null distribution, scipy's rule."""
        counts = self.null_distribution(doubled_ranks)
        total = float(2 ** len(doubled_ranks))
        below = float(counts[:t2 + 1].sum()) / total
        above = float(counts[t2:].sum()) / total
        return min(1.0, min(below, above) * 2)

    def _fill(self, todo: dict[tuple[tuple[int, ...], int], np.ndarray]) -> None:
        """Work out the p of the keys ``todo`` (each with a representative sample of its
        non-zero differences): conditional ones from the null distribution, the others in
        one call of the report's test per (method, n)."""
        batches: dict[tuple[str, int], list[tuple[tuple[tuple[int, ...], int], np.ndarray]]] = {}
        for key, nonzero in todo.items():
            self.computed += 1
            if not key[0]:
                self.pvalues[key] = math.nan
                continue
            label = wilcoxon_method(nonzero)[1]
            if label == "exact-conditional":
                self.pvalues[key] = self._conditional(*key)
            else:
                batches.setdefault((label, nonzero.size), []).append((key, nonzero))
        for items in batches.values():
            p, _label = wilcoxon_pvalue(np.vstack([x for _, x in items]))
            for (key, _x), value in zip(items, np.atleast_1d(p), strict=True):
                self.pvalues[key] = float(value)

    def pvalue(self, diff: np.ndarray) -> float:
        """The two-sided p of the differences ``diff`` (shape ``(n,)``; zeros and NaN
        dropped); NaN when none is left. Equal to :func:`analysis.stats.ranks.wilcoxon_paired`'s
        ``p`` for the same differences."""
        return float(self.pvalues_of(np.asarray(diff, float)[None, :])[0])

    def pvalues_of(self, diffs: np.ndarray) -> np.ndarray:
        """:meth:`pvalue` of every row of ``diffs`` (shape ``(m, n)``); returns shape ``(m,)``."""
        d = np.asarray(diffs, float)
        if d.ndim != 2:
            raise AnalysisError(f"differences must be a (samples, n) array, got shape {d.shape}")
        self.lookups += d.shape[0]
        if d.shape[1] == 0:
            return np.full(d.shape[0], np.nan)
        keep = np.isfinite(d) & (d != 0)
        ranks = sps.rankdata(np.where(keep, np.abs(d), np.nan), axis=1, nan_policy="omit")
        doubled = np.where(keep, np.rint(2 * np.nan_to_num(ranks)), -1).astype(np.int64)
        t2 = np.where(keep & (d > 0), doubled, 0).sum(axis=1)
        keys = np.column_stack([t2, np.sort(doubled, axis=1)])
        uniq, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        wanted = [(tuple(int(v) for v in row[1:] if v >= 0), int(row[0])) for row in uniq]
        todo = {key: d[at][keep[at]] for key, at in zip(wanted, first, strict=True)
                if key not in self.pvalues}
        if todo:
            self._fill(todo)
        out = np.array([self.pvalues[key] for key in wanted])
        return out[inverse.ravel()]


# --------------------------------------------------------------------------- samplers
class DifferenceSampler(Protocol):
    """Where simulated participants' differences come from."""

    @property
    def tests(self) -> tuple[str, ...]: ...

    def draw(self, rng: np.random.Generator, reps: int, n: int) -> np.ndarray:
        """Differences of ``reps`` studies of ``n`` participants: shape ``(reps, n, k)`` for
        the ``k`` tests; NaN where a participant gives no pair."""
        ...


@dataclass(frozen=True)
class PilotDifferences:
    """A pilot's paired differences: ``values[i, j]`` is participant ``i``'s ``x_a - x_b`` in
    test ``j`` (rating points; NaN: no pair). Shape ``(n_participants, k)``."""

    values: np.ndarray
    tests: tuple[str, ...]
    participants: tuple[str, ...]
    source: str = ""

    def __post_init__(self) -> None:
        v = np.asarray(self.values, float)
        if v.ndim != 2 or v.shape != (len(self.participants), len(self.tests)):
            raise AnalysisError(f"pilot differences: shape {v.shape} does not match "
                                f"{len(self.participants)} participants x {len(self.tests)} tests")
        if v.shape[0] == 0:
            raise AnalysisError("pilot differences: no participant")
        object.__setattr__(self, "values", v)

    def draw(self, rng: np.random.Generator, reps: int, n: int) -> np.ndarray:
        """``reps x n`` participants drawn with replacement, each with their whole row."""
        return self.values[rng.integers(0, self.values.shape[0], size=(reps, n))]

    def resampled(self, rng: np.random.Generator) -> PilotDifferences:
        """A bootstrap pilot: as many participants, drawn with replacement."""
        m = self.values.shape[0]
        idx = np.asarray(rng.integers(0, m, size=m)).tolist()
        return PilotDifferences(self.values[idx], self.tests,
                                tuple(self.participants[i] for i in idx), self.source)

    def frame(self) -> pd.DataFrame:
        """Long table: ``participant``, ``test``, ``diff`` (NaN pairs left out)."""
        df = pd.DataFrame(self.values, index=list(self.participants), columns=list(self.tests))
        long = df.rename_axis("participant").reset_index().melt(
            id_vars="participant", var_name="test", value_name="diff")
        return long.dropna(subset=["diff"]).reset_index(drop=True)


@dataclass(frozen=True)
class AssumedEffect:
    """Differences drawn independently for every participant and test from an assumed
    discrete distribution: ``probabilities[j, v]`` is the chance of difference ``values[v]``
    (rating points) in test ``j``. Shapes ``(m,)`` and ``(k, m)``, rows summing to 1."""

    values: np.ndarray
    probabilities: np.ndarray
    tests: tuple[str, ...]

    def __post_init__(self) -> None:
        v = np.asarray(self.values, float)
        p = np.asarray(self.probabilities, float)
        if p.ndim == 1:
            p = np.tile(p, (len(self.tests), 1))
        if v.ndim != 1 or p.shape != (len(self.tests), v.size):
            raise AnalysisError(f"assumed effect: probabilities of shape {p.shape} do not "
                                f"match {len(self.tests)} tests x {v.size} values")
        if (p < 0).any() or not np.allclose(p.sum(axis=1), 1.0):
            raise AnalysisError("assumed effect: each test's probabilities must be >= 0 and "
                                "sum to 1")
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "probabilities", p)

    def draw(self, rng: np.random.Generator, reps: int, n: int) -> np.ndarray:
        cols = [rng.choice(self.values, size=(reps, n), p=self.probabilities[j])
                for j in range(self.probabilities.shape[0])]
        return np.stack(cols, axis=-1)


# --------------------------------------------------------------------------- simulation
def holm_rows(p: np.ndarray) -> np.ndarray:
    """Holm-adjusted p-values of every row of ``p`` (shape ``(reps, k)``), NaN entries left
    out of their row's family and kept NaN: row by row what :func:`analysis.stats.ranks.holm`
    (statsmodels ``multipletests``) returns, the same floating-point steps (sorted p times
    ``m, m-1, .., 1``, running maximum, clipped at 1), vectorised; statsmodels runs a garbage
    collection per call, which a power curve of 10^5 families cannot afford."""
    p = np.asarray(p, float)
    ok = np.isfinite(p)
    m = ok.sum(axis=1, keepdims=True)
    order = np.argsort(np.where(ok, p, np.inf), axis=1, kind="stable")
    sorted_p = np.take_along_axis(p, order, axis=1)
    factor = (m - np.arange(p.shape[1])[None, :]).astype(float)
    with np.errstate(invalid="ignore"):
        raw = np.where(np.take_along_axis(ok, order, axis=1), sorted_p * factor, -np.inf)
    adj = np.minimum(np.maximum.accumulate(raw, axis=1), 1.0)
    out = np.full(p.shape, np.nan)
    np.put_along_axis(out, order, adj, axis=1)
    return np.where(ok, out, np.nan)


def _rejections(p: np.ndarray, alpha: float, adjust: bool) -> np.ndarray:
    """Which tests reject, per simulated study: ``p`` shape ``(reps, k)`` -> bool, same
    shape; the report's rule, (Holm-adjusted) p below ``alpha``."""
    if adjust:
        p = holm_rows(p)
    with np.errstate(invalid="ignore"):
        return np.asarray((p < alpha) & np.isfinite(p), bool)


def _simulate(sampler: DifferenceSampler, n: int, reps: int, *, options: PowerOptions,
              rng: np.random.Generator, cache: SignedRankCache) -> np.ndarray:
    """Rejections of ``reps`` studies of ``n`` participants: bool ``(reps, k)``."""
    d = sampler.draw(rng, reps, n)
    p = np.column_stack([cache.pvalues_of(d[:, :, j]) for j in range(d.shape[2])])
    return _rejections(p, options.alpha, options.holm)


def _rows(tests: Sequence[str], n: int, rej: np.ndarray, level: float) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    reps = rej.shape[0]
    for name, hits in zip([*tests, FAMILY], [*rej.T, rej.any(axis=1)], strict=True):
        k = int(hits.sum())
        lo, hi = proportion_confint(k, reps, alpha=1 - level, method="wilson")
        out.append({"test": name, "n": n, "reps": reps, "rejections": k, "power": k / reps,
                    "ci_low": float(lo), "ci_high": float(hi)})
    return out


def power_curve(sampler: DifferenceSampler, options: PowerOptions, rng: np.random.Generator,
                cache: SignedRankCache | None = None) -> pd.DataFrame:
    """Power of every test of the family (and of the family: :data:`FAMILY`) for
    N = ``n_min .. n_max`` participants.

    Returns
    -------
    Columns :data:`POWER_COLUMNS`, one row per test x N: ``rejections`` of ``reps``
    simulated studies, ``power`` their share, ``ci_low`` / ``ci_high`` its Wilson interval.
    """
    cache = cache or SignedRankCache()
    rows: list[dict[str, object]] = []
    for n in range(options.n_min, options.n_max + 1):
        rej = _simulate(sampler, n, options.reps, options=options, rng=rng, cache=cache)
        rows += _rows(sampler.tests, n, rej, options.ci_level)
    return pd.DataFrame(rows, columns=list(POWER_COLUMNS))


def n_needed(curve: pd.DataFrame, target: float) -> dict[str, int | None]:
    """Per test of ``curve`` (:func:`power_curve`), the smallest N whose estimated power is
    at least ``target``; None when no N of the curve reaches it."""
    out: dict[str, int | None] = {}
    for name, part in curve.groupby("test", sort=False):
        hit = part.loc[part["power"] >= target, "n"]
        out[str(name)] = int(hit.min()) if len(hit) else None
    return out


def _first_reaching(sampler: DifferenceSampler, options: PowerOptions, names: Sequence[str],
                    rng: np.random.Generator, cache: SignedRankCache) -> dict[str, float]:
    """N needed for each of ``names`` (tests or :data:`FAMILY`; inf: not within ``n_max``)
    with ``boot_reps`` studies per N, scanning N upwards and stopping once all are found."""
    labels = [*sampler.tests, FAMILY]
    found = dict.fromkeys(names, math.inf)
    for n in range(options.n_min, options.n_max + 1):
        rej = _simulate(sampler, n, options.boot_reps, options=options, rng=rng,
                        cache=cache)
        power = dict(zip(labels, np.append(rej.mean(axis=0), rej.any(axis=1).mean()),
                         strict=True))
        for name in names:
            if power[name] >= options.target and math.isinf(found[name]):
                found[name] = float(n)
        if all(math.isfinite(v) for v in found.values()):
            break
    return found


@dataclass
class PowerResult:
    """A sample-size estimate: the power curve, the N needed per test with its bootstrap
    distribution (:data:`NEEDED_COLUMNS`; ``n_needed`` inf when ``n_max`` does not reach the
    target; ``boot_*`` are order statistics of the bootstrap pilots' N, inf where fewer than
    that share reached the target by ``n_max``, NaN when not bootstrapped), the
    settings and what it cost (``elapsed_s``, the cache's counters)."""

    curve: pd.DataFrame
    needed: pd.DataFrame
    options: PowerOptions
    tests: tuple[str, ...]
    boot_n: pd.DataFrame
    elapsed_s: float
    curve_s: float
    boot_s: float
    cache: SignedRankCache

    def power_at(self, test: str, n: int) -> pd.Series:
        """The curve's row of ``test`` at ``n`` participants."""
        row = self.curve[(self.curve["test"] == test) & (self.curve["n"] == n)]
        if row.empty:
            raise AnalysisError(f"no power estimate for test {test!r} at n = {n}")
        return row.iloc[0]


def plan_sample_size(sampler: DifferenceSampler, options: PowerOptions,
                     rng: np.random.Generator) -> PowerResult:
    """The power curve and the N needed for ``options.target`` power, with the outer
    bootstrap of the pilot when ``sampler`` is a :class:`PilotDifferences` and
    ``options.n_boot`` > 0 (``rng`` drives every draw, so a seed gives the same result)."""
    cache = SignedRankCache()
    t0 = time.perf_counter()
    curve = power_curve(sampler, options, rng, cache)
    t1 = time.perf_counter()
    names = [*sampler.tests, FAMILY]
    point = n_needed(curve, options.target)
    reached = [name for name in names if point[name] is not None]
    boots: list[dict[str, float]] = []
    if isinstance(sampler, PilotDifferences) and reached:
        for _ in range(options.n_boot):
            boots.append(_first_reaching(sampler.resampled(rng), options, reached, rng, cache))
    t2 = time.perf_counter()
    boot_n = pd.DataFrame(boots, columns=reached)
    rows = []
    for name in names:
        n_pt = point[name]
        vals = boot_n[name].to_numpy(float) if name in boot_n else np.zeros(0)
        qs = ([float(np.quantile(vals, 0.025, method="lower")),
               float(np.quantile(vals, 0.5, method="nearest")),
               float(np.quantile(vals, 0.975, method="higher"))]
              if vals.size else [math.nan] * 3)
        at = curve[(curve["test"] == name) & (curve["n"] == n_pt)]["power"]
        rows.append({"test": name, "n_needed": math.inf if n_pt is None else float(n_pt),
                     "power_at_n": float(at.iloc[0]) if len(at) else math.nan,
                     "n_boot": int(vals.size),
                     "boot_reached": float(np.isfinite(vals).mean()) if vals.size else math.nan,
                     "boot_low": qs[0], "boot_median": qs[1], "boot_high": qs[2]})
    needed = pd.DataFrame(rows, columns=list(NEEDED_COLUMNS))
    return PowerResult(curve=curve, needed=needed, options=options, tests=tuple(sampler.tests),
                       boot_n=boot_n, elapsed_s=t2 - t0, curve_s=t1 - t0, boot_s=t2 - t1,
                       cache=cache)
