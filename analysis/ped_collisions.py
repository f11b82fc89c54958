"""The pedestrian MPC planners' collisions, from stored benchmark rows (``docs/ped-collisions.md``).

Example::

    python -m analysis.ped_collisions                       # the committed rows, results/tables732
    python -m analysis.ped_collisions --against out/pedc    # a rerun of the colliding trials

It prints, for each planner of ``--planners`` found in ``--rows`` (a ``crowdnav bench --out``
folder; every part in its ``rows/``): the Table I summary (:func:`analysis.summary.summary_table`:
SR, MinD, PL as means over the scenarios; collision and time-out counts), then per planner the
trials that collided in ``--mode`` (default offline), their count per scene, and the
``crowdnav bench`` command that reruns exactly those trials. ``--against DIR`` reads the rows of
such a rerun and compares each of its trials with the stored row: outcome, step count and MinD.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analysis.bench.store import read_parts
from analysis.errors import AnalysisError
from analysis.summary import format_summary, summary_table

PLANNERS: tuple[str, ...] = (
    "ped-nopred", "ped-linear", "ped-sgan",
    "ped-nopred-boundary", "ped-linear-boundary", "ped-sgan-boundary",
)
"""The pedestrian planners of Table I and their boundary-cost variants."""

COMPARED: tuple[str, ...] = ("outcome", "steps", "min_ped_dist_all_m")
"""Per-trial columns a rerun must reproduce (MinD to 1e-9 m)."""


@dataclass(frozen=True)
class Collisions:
    """The trials of one planner that collided in one mode and perception."""

    planner: str
    mode: str
    perception: str
    trial_ids: tuple[int, ...]
    per_scene: dict[str, int]

    def rerun_command(self, out: str) -> str:
        """The ``crowdnav bench`` call that reruns these trials (the benchmark's defaults)."""
        ids = ",".join(str(i) for i in self.trial_ids)
        return (f"crowdnav bench --planners {self.planner} --modes {self.mode} --perception "
                f"{self.perception} --time-factor 6 --trial-ids {ids} --out {out}")


def load_rows(rows_dir: str | Path, planners: Sequence[str]) -> pd.DataFrame:
    """The stored rows of ``planners`` in the bench folder ``rows_dir``."""
    df = read_parts(rows_dir)
    if df.empty:
        raise AnalysisError(f"{Path(rows_dir) / 'rows'}: no stored rows")
    df = df[df["planner"].isin(planners)]
    order = {p: i for i, p in enumerate(planners)}
    return df.assign(_order=df["planner"].map(order)).sort_values(
        ["_order", "mode", "trial_id"], kind="stable").drop(columns="_order").reset_index(drop=True)


def collisions(rows: pd.DataFrame, *, mode: str, perception: str = "perfect") -> list[Collisions]:
    """Per planner (in order of appearance), its colliding trials in ``mode`` x ``perception``."""
    part = rows[(rows["mode"] == mode) & (rows["perception"] == perception)]
    out = []
    for planner, g in part.groupby("planner", sort=False):
        hit = g[g["collision"].astype(bool)]
        out.append(Collisions(
            planner=str(planner), mode=mode, perception=perception,
            trial_ids=tuple(sorted(int(i) for i in hit["trial_id"])),
            per_scene={str(s): int(n) for s, n in hit["scene"].value_counts().sort_index().items()},
        ))
    return out


def compare(stored: pd.DataFrame, rerun: pd.DataFrame) -> pd.DataFrame:
    """One row per trial of ``rerun``: the stored and rerun values of :data:`COMPARED`, and
    ``same`` (outcome and steps equal, MinD within 1e-9 m). A rerun trial with no stored row
    raises :class:`AnalysisError`."""
    keys = ["planner", "mode", "perception", "trial_id"]
    both = rerun[[*keys, *COMPARED]].merge(stored[[*keys, *COMPARED]], on=keys, how="left",
                                          suffixes=("", "_stored"), indicator=True)
    lost = both[both["_merge"] != "both"]
    if not lost.empty:
        raise AnalysisError(f"no stored row for rerun trials {sorted(lost['trial_id'])}")
    both["same"] = (
        (both["outcome"] == both["outcome_stored"]) & (both["steps"] == both["steps_stored"])
        & ((both["min_ped_dist_all_m"] - both["min_ped_dist_all_m_stored"]).abs() <= 1e-9)
    )
    return both.drop(columns="_merge")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.ped_collisions",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="results/tables732", metavar="DIR",
                        help="bench folder of the stored rows (default results/tables732)")
    parser.add_argument("--planners", default=",".join(PLANNERS),
                        help="comma-separated planners (default the ped planners and variants)")
    parser.add_argument("--mode", default="offline", help="mode whose collisions are listed")
    parser.add_argument("--against", default=None, metavar="DIR",
                        help="a rerun's bench folder: compare its trials with the stored rows")
    args = parser.parse_args(argv)
    rows = load_rows(args.rows, [p for p in args.planners.split(",") if p])
    print(f"rows: {args.rows} ({len(rows)} trials)")
    print(format_summary(summary_table(rows)))
    for c in collisions(rows, mode=args.mode):
        scenes = ", ".join(f"{s} {n}" for s, n in c.per_scene.items()) or "none"
        print(f"\n{c.planner} {c.mode}/{c.perception}: collisions {len(c.trial_ids)} ({scenes})")
        if c.trial_ids:
            print(f"  trials: {' '.join(str(i) for i in c.trial_ids)}")
            print(f"  rerun:  {c.rerun_command(f'out/pedc-{c.planner}')}")
    if args.against:
        cmp = compare(rows, read_parts(args.against))
        print(f"\nrerun {args.against}: {int(cmp['same'].sum())} of {len(cmp)} trials as stored "
              "(outcome, steps, MinD)")
        for r in cmp[~cmp["same"]].itertuples(index=False):
            print(f"  {r.planner} trial {r.trial_id}: {r.outcome} {r.steps} steps "
                  f"(stored {r.outcome_stored} {r.steps_stored})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
