"""Result storage: one Parquet part per finished job, consolidated into ``trials.parquet``."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

TRIALS_FILE = "trials.parquet"
ROWS_DIR = "rows"


def rows_dir(out: str | Path) -> Path:
    return Path(out) / ROWS_DIR


def part_path(out: str | Path, key: str) -> Path:
    return rows_dir(out) / f"{key}.parquet"


def done_keys(out: str | Path) -> set[str]:
    """Keys of the jobs whose part file exists in ``out/rows``."""
    d = rows_dir(out)
    if not d.is_dir():
        return set()
    return {p.stem for p in d.glob("*.parquet")}


def read_parts(out: str | Path) -> pd.DataFrame:
    """Every finished job stored in ``out/rows`` (one row each), whatever run stored it: the
    table of a folder that several runs added to (e.g. one planner at a time). Reads only."""
    parts = sorted(rows_dir(out).glob("*.parquet")) if rows_dir(out).is_dir() else []
    if not parts:
        return pd.DataFrame()
    table = pa.concat_tables([pq.read_table(p) for p in parts], promote_options="permissive")
    return table.to_pandas().drop_duplicates("job_key").reset_index(drop=True)


def write_part(out: str | Path, row: Mapping[str, Any]) -> Path:
    """Store one finished job atomically (temporary file, then rename)."""
    path = part_path(out, str(row["job_key"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp")
    pq.write_table(pa.Table.from_pylist([dict(row)]), tmp)
    os.replace(tmp, path)
    return path


def consolidate(
    out: str | Path, keys: Sequence[str], *, fresh: Iterable[str] = ()
) -> pd.DataFrame:
    """The rows of ``keys`` in that order, also written to ``out/trials.parquet``.

    Rows come from the part files, except that a row already in the previous
    ``trials.parquet`` is taken from there (one read instead of one per part) unless its key is
    in ``fresh`` (rerun in this call) or its part file is gone.
    """
    path = Path(out) / TRIALS_FILE
    wanted = list(dict.fromkeys(keys))
    fresh_set = set(fresh)
    tables: list[pa.Table] = []
    reuse: set[str] = set()
    if path.is_file():
        previous = pq.read_table(path)
        if "job_key" in previous.column_names:
            stored = done_keys(out)
            reuse = (set(wanted) - fresh_set) & stored
            keep = pc.is_in(previous["job_key"], value_set=pa.array(sorted(reuse), pa.string()))
            previous = previous.filter(keep)
            reuse = set(previous["job_key"].to_pylist())
            tables.append(previous)
    tables.extend(pq.read_table(part_path(out, k)) for k in wanted if k not in reuse)
    if tables:
        table = pa.concat_tables(tables, promote_options="permissive")
        df = table.to_pandas()
        position = {k: i for i, k in enumerate(wanted)}
        df = df.iloc[np.argsort(df["job_key"].map(position).to_numpy(), kind="stable")]
        df = df.drop_duplicates("job_key").reset_index(drop=True)
    else:
        df = pd.DataFrame()
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return df


