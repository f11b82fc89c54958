"""HTML of the reports: a Jinja2 environment on ``analysis/report/templates`` and the number
formats.

Every number a report prints goes through one of the filters here, and every table cell that
holds a number also carries the unrounded value in ``data-v`` (``{{ x | cell(3) }}``), so a test
or a reader's script can check the page against the data it was made from.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import jinja2
from markupsafe import Markup, escape


def templates_dir() -> Path:
    """The reports' templates: ``analysis/report/templates`` (package data of the wheel)."""
    return Path(__file__).resolve().parent / "templates"


def _finite(value: Any) -> bool:
    try:
        return value is not None and math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def num(value: Any, digits: int = 3) -> str:
    """``value`` with ``digits`` decimals; an en dash for missing / NaN values."""
    if not _finite(value):
        return "\u2013"
    return f"{float(value):.{digits}f}"


def pvalue(value: Any) -> str:
    """A p-value: 3 decimals, ``<0.001`` below that, an en dash when missing."""
    if not _finite(value):
        return "\u2013"
    v = float(value)
    return "<0.001" if v < 0.001 else f"{v:.3f}"


def seconds(value: Any) -> str:
    """Planner seconds per step the way the paper prints them (``<0.001`` below 1 ms)."""
    if not _finite(value):
        return "\u2013"
    return "<0.001" if float(value) < 0.001 else f"{float(value):.3f}"


def cell(value: Any, digits: int = 3, kind: str = "num", cls: str = "", **data: Any) -> Markup:
    """A ``<td>`` with the formatted value, the exact one in ``data-v`` and ``data-<key>``
    attributes for the keyword arguments (``kind``: ``num``, ``p`` or ``s``)."""
    text = {"num": lambda v: num(v, digits), "p": pvalue, "s": seconds}[kind](value)
    exact = repr(float(value)) if _finite(value) else ""
    attrs = "".join(f' data-{escape(k)}="{escape(v)}"' for k, v in data.items())
    return Markup(f'<td class="n {escape(cls)}" data-v="{escape(exact)}"{attrs}>'
                  f"{escape(text)}</td>")


def environment() -> jinja2.Environment:
    """The reports' Jinja2 environment (autoescaped, undefined names are errors)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters.update(num=num, pvalue=pvalue, seconds=seconds, cell=cell)
    return env


def render(template: str, out_path: str | Path, **context: Any) -> Path:
    """Render ``template`` with ``context`` to ``out_path`` (UTF-8); returns the path."""
    html = environment().get_template(template).render(**context)
    path = Path(out_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html, encoding="utf-8")
    return path
