"""Figure helpers shared by the reports: a matplotlib figure -> an embeddable data URI.

Figures use matplotlib's Agg backend and a print-friendly style (white background, 9-10 pt
text, colour-blind-safe palette); charts are embedded as SVG (sharp when printed), dense
scatter/trajectory figures as 150 dpi PNG.
"""

from __future__ import annotations

import base64
import io
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

PALETTE: tuple[str, ...] = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00",
                            "#56B4E9", "#F0E442", "#000000")
"""Okabe-Ito colours (colour-blind safe), in the order planners are given them."""

STYLE: Any = {
    "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
    "axes.spines.top": False, "axes.spines.right": False, "figure.facecolor": "white",
    "svg.fonttype": "none",
}


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def new_figure(width_in: float, height_in: float, ncols: int = 1, nrows: int = 1,
               **kw: Any) -> tuple[Any, Any]:
    """``plt.subplots`` under :data:`STYLE`."""
    with plt.rc_context(STYLE):
        return plt.subplots(nrows, ncols, figsize=(width_in, height_in), **kw)


def to_data_uri(fig: Any, fmt: Literal["svg", "png"] = "svg") -> str:
    """The figure as a ``data:`` URI (closes the figure)."""
    buf = io.BytesIO()
    with plt.rc_context(STYLE):
        fig.savefig(buf, format=fmt, dpi=150, bbox_inches="tight")
    plt.close(fig)
    mime = "image/svg+xml" if fmt == "svg" else "image/png"
    return f"data:{mime};base64,{base64.b64encode(buf.getvalue()).decode('ascii')}"
