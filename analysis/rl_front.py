"""crowdattn-rl states side by side on the benchmark, against the issue-23 bars.

Example::

    python -m analysis.rl_front committed=results/tables732 u150=out/rl23-bench \\
        u425=out/rl23c-425-bench --figure docs/img/rl_front.png --csv out/rl_front.csv

Each ``LABEL=DIR`` is a ``crowdnav bench`` folder holding crowdattn-rl rows of one policy
(``--sweep checkpoint=PATH``; its stored rows, :func:`analysis.bench.store.read_parts`). Per
folder, in ``--mode`` (offline) and perfect perception, one row
(:func:`front_table`): SR, MinD and PL in the paper's layout (the mean of the scene x task
means, :func:`analysis.summary.summary_table`), collisions, time-outs, each scene's SR (the
mean of its tasks' success rates), ``path_ratio`` (median path length over start-goal
distance of the successful trials) and ``bars_met`` (:data:`BARS`: SR >= 0.97, UNIV >= 0.93,
MinD >= 0.80 m, PL <= 18 m). ``--figure`` draws SR against PL, one point per folder, with
the bars dashed: the front along which collisions turn into detours and time-outs.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.bench.store import read_parts
from analysis.summary import summary_table

#: The issue-23 bars of the pure policy offline (the online and step-time bars are not here).
BARS: dict[str, float] = {"SR": 0.97, "SR_univ": 0.93, "MinD_m": 0.80, "PL_m": 18.0}


def load_trials(folder: str | Path, planner: str = "crowdattn-rl") -> pd.DataFrame:
    """The rows of ``planner`` in a bench folder: its stored rows (every mode run into it; also
    the per-planner files of ``results/tables732``). ValueError when the folder holds several
    settings (sweeps) of the planner: one policy per folder."""
    df = read_parts(folder)
    if df.empty:
        raise FileNotFoundError(f"{folder}: no rows/*.parquet stored")
    df = df[df["planner"] == planner]
    if df.empty:
        raise ValueError(f"{folder}: no rows of {planner}")
    if "sweep" in df and df["sweep"].nunique() > 1:
        raise ValueError(f"{folder}: {planner} rows of {df['sweep'].nunique()} settings "
                         f"({', '.join(sorted(df['sweep'].unique()))}): one policy per folder")
    return df


def front_table(runs: Mapping[str, pd.DataFrame], *, mode: str = "offline",
                perception: str = "perfect") -> pd.DataFrame:
    """One row per label of ``runs`` (label -> trials, one policy each) in ``mode`` and
    ``perception``; columns in the module docstring."""
    out = []
    for label, trials in runs.items():
        df = trials[(trials["mode"] == mode) & (trials["perception"] == perception)]
        if df.empty:
            raise ValueError(f"{label}: no {mode} {perception} rows")
        s = summary_table(df)
        if len(s) != 1:
            raise ValueError(f"{label}: rows of {len(s)} settings, expected one policy")
        row = s.iloc[0]
        scene_sr = (df.assign(success=df["success"].astype(float))
                    .groupby(["scene", "task"])["success"].mean().groupby(level="scene").mean())
        ok = df["success"].astype(bool)
        straight = np.hypot(df["goal_x_m"] - df["start_x_m"], df["goal_y_m"] - df["start_y_m"])
        ratio = (df["path_length_m"] / straight)[ok & (straight > 0)]
        sr, mind, pl = float(row["SR"]), float(row["MinD_m"]), float(row["PL_m"])
        rec: dict[str, object] = {
            "label": label, "n_trials": int(row["n_trials"]), "SR": sr, "MinD_m": mind,
            "PL_m": pl, "collisions": int(row["collisions"]), "timeouts": int(row["timeouts"]),
            "path_ratio": float(ratio.median()) if len(ratio) else float("nan"),
        }
        rec.update({f"SR_{scene}": float(v) for scene, v in scene_sr.items()})
        met = [sr >= BARS["SR"], mind >= BARS["MinD_m"], pl <= BARS["PL_m"]]
        if "univ" in scene_sr.index:
            met.append(float(scene_sr["univ"]) >= BARS["SR_univ"])
        rec["bars_met"] = f"{sum(met)}/{len(met)}"
        out.append(rec)
    return pd.DataFrame(out)


def plot_front(table: pd.DataFrame, path: str | Path) -> None:
    """SR against PL, one labelled point per row of :func:`front_table`, the bars dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.axhline(BARS["SR"], ls="--", color="grey", lw=0.8)
    ax.axvline(BARS["PL_m"], ls="--", color="grey", lw=0.8)
    ax.scatter(table["PL_m"], table["SR"], c=table["collisions"], cmap="viridis", s=40)
    lo, hi = ax.get_xlim()
    ax.fill_between([lo, BARS["PL_m"]], BARS["SR"], 1.0, color="tab:green", alpha=0.08,
                    label="the bars")
    ax.set_xlim(lo, hi)
    for i, (_, r) in enumerate(table.sort_values("PL_m").iterrows()):
        ax.annotate(f"{r['label']} ({r['collisions']} coll, {r['timeouts']} t/o)",
                    (r["PL_m"], r["SR"]), fontsize=7, textcoords="offset points",
                    xytext=(4, 4 if i % 2 == 0 else -11))
    ax.legend(loc="lower right", fontsize=7)
    ax.set_xlabel("PL m (mean of scene x task means)")
    ax.set_ylabel("SR offline")
    ax.set_title("crowdattn-rl states on the 732 trials; bars dashed (SR >= 0.97, PL <= 18 m)",
                 fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _label_dir(text: str) -> tuple[str, str]:
    label, sep, folder = text.partition("=")
    if not sep or not label or not folder:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LABEL=DIR")
    return label, folder


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.rl_front",
                                description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=_label_dir, metavar="LABEL=DIR")
    p.add_argument("--mode", default="offline", choices=("offline", "online"))
    p.add_argument("--planner", default="crowdattn-rl")
    p.add_argument("--figure", default=None, help="write the SR-PL figure here (PNG)")
    p.add_argument("--csv", default=None, help="write the table here")
    args = p.parse_args(argv)
    try:
        runs = {label: load_trials(folder, args.planner) for label, folder in args.runs}
        table = front_table(runs, mode=args.mode)
    except (FileNotFoundError, ValueError) as exc:
        p.error(str(exc))
    with pd.option_context("display.width", 200):
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.csv:
        Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.csv, index=False)
    if args.figure:
        plot_front(table, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
