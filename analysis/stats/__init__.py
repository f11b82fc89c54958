"""Statistics of the benchmark and of the field study: long DataFrames in, tidy DataFrames out.

Every function takes a long table (one row per observation) and names its columns
(``dv=`` the measured value, ``within=`` the condition column, ``subject=`` the column(s) that
pair observations), pingouin style, and returns a DataFrame with fixed columns.

- :mod:`analysis.stats.paired`: paired pairs (:func:`paired_values`), TOST equivalence
  (statsmodels ``ttost_paired``), mean differences with bootstrap CIs
  (``scipy.stats.bootstrap``), the MinD ratio of group vs pedestrian methods, and the
  benchmark-wide tables built from them.
- :mod:`analysis.stats.ranks`: Wilcoxon signed-rank (scipy; exact p-values for small samples),
  the matched-pairs rank-biserial correlation, Holm correction (statsmodels
  ``multipletests``), medians and IQR, the per-scenario x item family of the field study.
- :mod:`analysis.stats.power`: power and sample size of that family by simulation (a pilot's
  participants resampled, the same test, cached exact null distributions, bootstrap of N).
"""

from __future__ import annotations

from analysis.stats.paired import (
    BOOT_COLUMNS,
    PAPER_MARGINS,
    RATIO_COLUMNS,
    TOST_COLUMNS,
    bootstrap_mean_diff,
    equivalence_table,
    group_planners,
    mind_ratio,
    paired_values,
    pedestrian_planners,
    tost_paired,
)
from analysis.stats.power import (
    NEEDED_COLUMNS,
    POWER_COLUMNS,
    AssumedEffect,
    PilotDifferences,
    PowerOptions,
    PowerResult,
    SignedRankCache,
    plan_sample_size,
    power_curve,
)
from analysis.stats.ranks import (
    IQR_COLUMNS,
    WILCOXON_COLUMNS,
    holm,
    median_iqr,
    rank_biserial,
    wilcoxon_family,
    wilcoxon_paired,
)

__all__ = [
    "BOOT_COLUMNS", "IQR_COLUMNS", "NEEDED_COLUMNS", "PAPER_MARGINS", "POWER_COLUMNS",
    "RATIO_COLUMNS", "TOST_COLUMNS", "AssumedEffect", "PilotDifferences", "PowerOptions",
    "PowerResult", "SignedRankCache", "plan_sample_size", "power_curve",
    "WILCOXON_COLUMNS", "bootstrap_mean_diff", "equivalence_table", "group_planners", "holm",
    "median_iqr", "mind_ratio", "paired_values", "pedestrian_planners", "rank_biserial",
    "tost_paired", "wilcoxon_family", "wilcoxon_paired",
]
