"""Shared builders of the report tests: a small real benchmark run and an HTML reader."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

from analysis.bench import BenchConfig, run_bench
from analysis.summary import write_summary

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "reports"
BENCH_PLANNERS = ("edge-mpc", "group-linear", "ped-linear")


def small_bench(out: Path) -> Path:
    """A real run: 3 planners x 2 generated trials per task of the synthetic scene, offline,
    perfect perception; writes ``trials.parquet`` and ``summary.csv`` into ``out``."""
    result = run_bench(BenchConfig(planners=BENCH_PLANNERS, scenes=("synthetic",),
                                   trials="generated", per_scenario=2, out=str(out)),
                       progress=False)
    write_summary(result.trials, out)
    return out


class Cells(HTMLParser):
    """Every ``<td>`` with a ``data-v`` attribute: its attributes, its text and its row's
    ``data-planner`` (as ``row-planner``)."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[dict[str, str]] = []
        self._open: dict[str, str] | None = None
        self._row: dict[str, str] = {}
        self.tables = 0
        self.images = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "tr":
            self._row = a
        if tag == "td" and "data-v" in a:
            self._open = {**a, "text": "", "row-planner": self._row.get("data-planner", "")}
        self.tables += tag == "table"
        self.images += tag == "img" and a.get("src", "").startswith("data:image/")

    def handle_data(self, data: str) -> None:
        if self._open is not None:
            self._open["text"] += data

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._open is not None:
            self.cells.append(self._open)
            self._open = None


def read_cells(html: str) -> Cells:
    parser = Cells()
    parser.feed(html)
    return parser
