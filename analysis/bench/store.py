"""Result storage: one Parquet part per finished job, consolidated into ``trials.parquet``."""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from crowdnav_base.files import write_atomically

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


PACK_GLOB = "*.parquet"


def pack(out: str | Path, dest: str | Path) -> list[Path]:
    """Add the finished jobs of ``out/rows`` to one file per planner and perception,
    ``dest/rows/<perception>-<planner>.parquet`` (rows sorted by job key; a file is replaced
    whole, atomically). Incremental: only the part files whose key no packed file holds yet
    are read. A packed folder is small enough to commit (a 732-trial setting in both modes is
    ~0.3 MB against ~18 MB of part files), reads like any run folder (:func:`read_parts`,
    ``crowdnav report bench DEST --all-rows``) and refills a run folder with :func:`unpack`,
    so a long run survives the machine it ran on. Returns the files written."""
    d = rows_dir(dest)
    packed = sorted(d.glob(PACK_GLOB)) if d.is_dir() else []
    have: set[str] = set()
    for path in packed:
        have.update(pq.read_table(path, columns=["job_key"])["job_key"].to_pylist())
    new = sorted(done_keys(out) - have)
    if not new:
        return []
    fresh = pa.concat_tables([pq.read_table(part_path(out, k)) for k in new],
                             promote_options="permissive").to_pandas()
    d.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for (perception, planner), part in fresh.groupby(["perception", "planner"], sort=True):
        path = d / f"{perception}-{planner}.parquet"
        if path.is_file():
            table = pa.concat_tables([pq.read_table(path), pa.Table.from_pandas(
                part, preserve_index=False)], promote_options="permissive")
            part = table.to_pandas()
        packed_df = part.drop_duplicates("job_key").sort_values("job_key")
        write_atomically(path, functools.partial(packed_df.to_parquet, index=False))
        written.append(path)
    return written


def unpack(src: str | Path, out: str | Path) -> int:
    """Write each row of the packed files in ``src/rows`` that ``out`` lacks as its own part
    file, so a run into ``out`` skips those jobs (resume). Returns the rows written."""
    have = done_keys(out)
    n = 0
    for path in sorted(rows_dir(src).glob(PACK_GLOB)) if rows_dir(src).is_dir() else []:
        for row in pq.read_table(path).to_pylist():
            if str(row["job_key"]) not in have:
                write_part(out, row)
                have.add(str(row["job_key"]))
                n += 1
    return n


def write_part(out: str | Path, row: Mapping[str, Any]) -> Path:
    """Store one finished job atomically (temporary file, then rename)."""
    path = part_path(out, str(row["job_key"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomically(path, lambda tmp: pq.write_table(pa.Table.from_pylist([dict(row)]),
                                                             tmp))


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
    write_atomically(path, lambda tmp: df.to_parquet(tmp, index=False))
    return df


