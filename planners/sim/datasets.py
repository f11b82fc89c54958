"""Loaders for the ETH/UCY pedestrian data (``shared/datasets/eth_ucy``).

Two sources, both returned as :class:`planners.types.Trajectories` (long format, sorted by
``(frame, ped_id)``, metres, m/s):

* :func:`load_sgan_split` reads the Social-GAN leave-one-out split files
  (``sgan_splits/{heldout}/{split}/*.txt``; tab-separated ``frame_id ped_id x y``), one record
  per file, at their nominal 0.4 s step.
* :func:`load_scene` reads the raw annotations (ETH ``obsmat.txt``, UCY ``.vsp`` splines),
  converts UCY pixels to metres and interpolates every track to 10 Hz on the scene's true time
  base (frame ``k`` is ``k * 0.1`` s after video frame 0).

Velocities are finite differences of the returned positions (central inside a track,
one-sided at its ends, zero for a single sample); see ``docs/data.md``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from planners.errors import CrowdNavError, DataFileError
from planners.paths import ENV_DATASET, dataset_root
from planners.types import Trajectories

SGAN_DT_S = 0.4
"""Nominal time step of the Social-GAN split files (one sample every 10 frame ids)."""
SGAN_FRAME_STEP = 10
"""Frame-id step between consecutive samples in the Social-GAN split files."""
SGAN_SPLITS: tuple[str, ...] = ("train", "val", "test")
SGAN_HELDOUT: tuple[str, ...] = ("eth", "hotel", "zara1", "zara2", "univ")
SIM_DT_S = 0.1
"""Time step of the interpolated raw scenes."""


# --------------------------------------------------------------------------- helpers


def resolve_root(root: str | Path | None) -> Path:
    """The dataset root: ``root`` if given, else :func:`planners.paths.dataset_root`.

    Raises
    ------
    CrowdNavError
        When no root is configured, saying where to get the data and how to point at it.
    """
    resolved = dataset_root(root)
    if resolved is None:
        raise CrowdNavError(
            "the ETH/UCY dataset root is not set: get the data from ../shared/datasets/eth_ucy "
            "(see its PROVENANCE.md and the README), then set the environment variable "
            f"{ENV_DATASET} or pass --dataset-root"
        )
    return resolved


def finite_difference_velocity(
    frame: np.ndarray, ped_id: np.ndarray, pos_m: np.ndarray, dt_s: float
) -> np.ndarray:
    """Per-pedestrian finite-difference velocities.

    Central differences ``(p[i+1] - p[i-1]) / (t[i+1] - t[i-1])`` inside a track, forward /
    backward differences at its first / last sample, zero for a one-sample track. Gaps in a
    track are honoured (the difference divides by the real time between samples).

    Parameters
    ----------
    frame : (N,) int frame indices (time = frame * dt_s).
    ped_id : (N,) int pedestrian ids.
    pos_m : (N, 2) positions in metres.
    dt_s : seconds per frame index.

    Returns
    -------
    (N, 2) velocities in m/s, in the order of the inputs.
    """
    n = frame.shape[0]
    vel = np.zeros((n, 2))
    if n < 2:
        return vel
    order = np.lexsort((frame, ped_id))
    p = pos_m[order]
    t = frame[order].astype(float) * dt_s
    pid = ped_id[order]
    same = pid[1:] == pid[:-1]  # (N-1,): sample i and i+1 belong to one track
    has_next = np.append(same, False)
    has_prev = np.insert(same, 0, False)
    idx = np.arange(n)
    nxt = np.where(has_next, idx + 1, idx)
    prv = np.where(has_prev, idx - 1, idx)
    span = t[nxt] - t[prv]
    ok = span > 0
    v_sorted = np.zeros((n, 2))
    v_sorted[ok] = (p[nxt[ok]] - p[prv[ok]]) / span[ok, None]
    vel[order] = v_sorted
    return vel


def make_trajectories(
    scene: str,
    dt_s: float,
    frame: np.ndarray,
    ped_id: np.ndarray,
    pos_m: np.ndarray,
    *,
    vel_mps: np.ndarray | None = None,
) -> Trajectories:
    """Build a read-only :class:`Trajectories` sorted by ``(frame, ped_id)``.

    ``vel_mps`` defaults to :func:`finite_difference_velocity` of the positions. The arrays are
    marked read-only because loaded scenes are cached and shared.
    """
    frame = np.asarray(frame, dtype=np.int64)
    ped_id = np.asarray(ped_id, dtype=np.int64)
    pos_m = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    if vel_mps is None:
        vel_mps = finite_difference_velocity(frame, ped_id, pos_m, dt_s)
    vel_mps = np.asarray(vel_mps, dtype=float).reshape(-1, 2)
    order = np.lexsort((ped_id, frame))
    arrays = [frame[order], ped_id[order], pos_m[order], vel_mps[order]]
    for a in arrays:
        a.flags.writeable = False
    return Trajectories(scene, float(dt_s), *arrays)


def _read_numeric_table(
    path: Path, ncols: int, sep: str | None
) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``ncols`` floats and their 1-based line numbers; blank lines skipped.

    A missing file or a malformed line raises :class:`DataFileError` naming file and line.
    """
    if not path.is_file():
        raise DataFileError(path, "file not found")
    rows: list[list[float]] = []
    linenos: list[int] = []
    with path.open() as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            parts = line.split(sep) if sep is not None else line.split()
            parts = [p for p in (s.strip() for s in parts) if p]
            if len(parts) != ncols:
                raise DataFileError(
                    path, f"expected {ncols} numbers, got {len(parts)}", line=lineno
                )
            try:
                values = [float(p) for p in parts]
            except ValueError:
                raise DataFileError(
                    path, f"expected {ncols} numbers, got {line.strip()!r}", line=lineno
                ) from None
            if not all(np.isfinite(values)):
                raise DataFileError(path, f"expected {ncols} finite numbers", line=lineno)
            rows.append(values)
            linenos.append(lineno)
    return np.asarray(rows, dtype=float).reshape(-1, ncols), np.asarray(linenos, dtype=np.int64)


def _as_int(values: np.ndarray, path: Path, what: str, linenos: np.ndarray) -> np.ndarray:
    ints = np.rint(values)
    bad = np.flatnonzero(np.abs(values - ints) > 1e-6)
    if bad.size:
        raise DataFileError(
            path, f"expected an integer {what}, got {values[bad[0]]}", line=int(linenos[bad[0]])
        )
    return ints.astype(np.int64)


# --------------------------------------------------------------------------- Social-GAN splits


@functools.lru_cache(maxsize=64)
def _load_sgan_file(path: Path) -> Trajectories:
    table, linenos = _read_numeric_table(path, 4, sep="\t")
    frame_id = _as_int(table[:, 0], path, "frame id", linenos)
    ped_id = _as_int(table[:, 1], path, "pedestrian id", linenos)
    bad = np.flatnonzero(frame_id % SGAN_FRAME_STEP != 0)
    if bad.size:
        raise DataFileError(
            path,
            f"expected frame ids in steps of {SGAN_FRAME_STEP}, got {frame_id[bad[0]]}",
            line=int(linenos[bad[0]]),
        )
    return make_trajectories(
        scene=path.stem,
        dt_s=SGAN_DT_S,
        frame=frame_id // SGAN_FRAME_STEP,
        ped_id=ped_id,
        pos_m=table[:, 2:4],
    )


def load_sgan_split(
    heldout: str, split: str, root: str | Path | None = None
) -> list[Trajectories]:
    """Read the Social-GAN leave-one-out split files of one held-out scene.

    Parameters
    ----------
    heldout : held-out scene, one of ``eth, hotel, zara1, zara2, univ``.
    split : ``train``, ``val`` or ``test`` (``test`` = the held-out scene itself).
    root : dataset root (default :func:`planners.paths.dataset_root`).

    Returns
    -------
    One :class:`Trajectories` per file of ``sgan_splits/{heldout}/{split}/*.txt`` in sorted
    file-name order: ``scene`` = file stem, ``dt_s`` = 0.4 (nominal), ``frame`` = frame id // 10,
    positions in metres, velocities = finite differences / 0.4 s per frame.

    Note: ``biwi_eth*`` files really step 0.667 s per sample (see ``docs/data.md``); this
    loader keeps the nominal 0.4 s that Social-GAN was trained with.
    """
    if heldout not in SGAN_HELDOUT:
        raise CrowdNavError(
            f"unknown held-out scene {heldout!r}; known: {', '.join(SGAN_HELDOUT)}"
        )
    if split not in SGAN_SPLITS:
        raise CrowdNavError(f"unknown split {split!r}; known: {', '.join(SGAN_SPLITS)}")
    folder = resolve_root(root) / "sgan_splits" / heldout / split
    if not folder.is_dir():
        raise DataFileError(folder, "split folder not found")
    files = sorted(folder.glob("*.txt"))
    if not files:
        raise DataFileError(folder, "no *.txt split files")
    return [_load_sgan_file(f.resolve()) for f in files]


__all__: Sequence[str] = (
    "SGAN_DT_S",
    "SIM_DT_S",
    "finite_difference_velocity",
    "load_sgan_split",
    "make_trajectories",
    "resolve_root",
)
