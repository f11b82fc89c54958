"""Loaders for the ETH/UCY pedestrian data (``shared/datasets/eth_ucy``).

Two sources, both returned as :class:`planners.types.Trajectories` (long format, sorted by
``(frame, ped_id)``, metres, m/s):

* :func:`load_sgan_split` reads the Social-GAN leave-one-out split files
  (``sgan_splits/{heldout}/{split}/*.txt``; tab-separated ``frame_id ped_id x y``), one record
  per file, at their nominal 0.4 s step.
* :func:`load_scene` reads the raw annotations (ETH ``obsmat.txt``, UCY ``.vsp`` splines),
  converts UCY pixels to metres and interpolates every track to 10 Hz on the scene's true time
  base (frame ``k`` is ``k * 0.1`` s after video frame 0).

Velocities: ETH and HOTEL (``obsmat.txt``) carry annotated velocities, which are used,
interpolated to 10 Hz like the positions (as the paper's code uses the file's velocities).
UCY has none; as the paper's loader does, each spline control point gets the velocity of the
segment that starts there (the last point: of the segment that ends there), and these are
interpolated to 10 Hz like the positions (:func:`segment_velocity`). ``velocity="annotated-ucy-fd"``
keeps our earlier UCY rule, finite differences of the returned positions (central inside a
track, one-sided at its ends, zero for a single sample); see ``docs/data.md``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from planners.errors import CrowdNavError, DataFileError
from planners.paths import ENV_DATASET, dataset_root
from planners.sim.scenes import SceneSpec, scene_spec
from planners.types import Trajectories

SGAN_DT_S = 0.4
"""Nominal time step of the Social-GAN split files (one sample every 10 frame ids)."""
SGAN_FRAME_STEP = 10
"""Frame-id step between consecutive samples in the Social-GAN split files."""
SGAN_TRUE_DT_S: dict[str, float] = {"biwi_eth": 10 / 15}
"""Real seconds per sample where it differs from 0.4 s, by file-stem prefix: ``biwi_eth*``
files step 10 frame ids of the 15 fps ETH video (0.667 s); see ``docs/data.md``."""
SGAN_SPLITS: tuple[str, ...] = ("train", "val", "test")
SGAN_HELDOUT: tuple[str, ...] = ("eth", "hotel", "zara1", "zara2", "univ")
SIM_DT_S = 0.1
"""Time step of the interpolated raw scenes."""
VelocitySource = Literal["annotated", "annotated-ucy-fd", "finite-difference"]
VELOCITY_SOURCES: tuple[VelocitySource, ...] = ("annotated", "annotated-ucy-fd",
                                                "finite-difference")
"""Where a raw scene's velocities come from (:func:`load_scene`)."""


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


def sgan_true_dt_s(stem: str) -> float:
    """Real seconds per sample of a Social-GAN split file named ``stem`` (0.4 unless ETH)."""
    for prefix, dt in SGAN_TRUE_DT_S.items():
        if stem.startswith(prefix):
            return dt
    return SGAN_DT_S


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

    Note: ``biwi_eth*`` files really step 0.667 s per sample (:func:`sgan_true_dt_s`,
    ``docs/data.md``); this loader keeps the nominal 0.4 s that Social-GAN was trained with.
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


# --------------------------------------------------------------------------- raw scenes

UCY_IMAGE_POINTS_PX = np.array([[476.0, 117.0], [562.0, 117.0], [562.0, 311.0], [476.0, 311.0]])
"""Image control points of the UCY pixel -> metre map (PROVENANCE.md §2)."""
UCY_WORLD_POINTS_M = np.array([[0.0, 0.0], [1.81, 0.0], [1.81, 4.63], [0.0, 4.63]]) + np.array(
    [17.5949, 9.665722]
)
"""World points matching :data:`UCY_IMAGE_POINTS_PX`, shifted into the benchmark's frame."""


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Direct linear transform: the 3x3 homography mapping ``src`` to ``dst``.

    Parameters
    ----------
    src, dst : (n, 2) corresponding points, n >= 4 (least squares when n > 4).

    Returns
    -------
    (3, 3) matrix ``H`` with ``H[2, 2] == 1`` such that ``dst ~ H @ [x, y, 1]``.
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or src.shape[0] < 4:
        raise ValueError("fit_homography needs two (n, 2) arrays with n >= 4")
    # Normalise both point sets (Hartley) for a well-conditioned system.
    def _norm(p: np.ndarray) -> np.ndarray:
        c = p.mean(axis=0)
        s = np.sqrt(2.0) / np.mean(np.linalg.norm(p - c, axis=1))
        return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])

    ts, td = _norm(src), _norm(dst)
    ps = np.c_[src, np.ones(len(src))] @ ts.T
    pd = np.c_[dst, np.ones(len(dst))] @ td.T
    rows = []
    for (x, y, w), (u, v, z) in zip(ps, pd, strict=True):
        rows.append([0, 0, 0, -z * x, -z * y, -z * w, v * x, v * y, v * w])
        rows.append([z * x, z * y, z * w, 0, 0, 0, -u * x, -u * y, -u * w])
    _, _, vt = np.linalg.svd(np.asarray(rows))
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.inv(td) @ hn @ ts
    return h / h[2, 2]


def apply_homography(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map ``(..., 2)`` points through the 3x3 homography ``h``; returns ``(..., 2)``."""
    pts = np.asarray(pts, float)
    hom = pts @ h[:, :2].T + h[:, 2]
    return hom[..., :2] / hom[..., 2:3]


UCY_HOMOGRAPHY = fit_homography(UCY_IMAGE_POINTS_PX, UCY_WORLD_POINTS_M)
"""UCY centred pixels (x right, y up, origin at the image centre) -> world metres."""


def ucy_pixels_to_metres(px: np.ndarray) -> np.ndarray:
    """Convert ``(..., 2)`` UCY ``.vsp`` pixel coordinates to metres."""
    return apply_homography(UCY_HOMOGRAPHY, px)


def _read_obsmat(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ETH ``obsmat.txt`` (``frame ped x z y vx vz vy``) -> ``(video_frame (N,), ped_id (N,),
    pos_vel (N, 4))`` with columns ``x, y`` (m) and ``vx, vy`` (m/s)."""
    table, linenos = _read_numeric_table(path, 8, sep=None)
    frame = _as_int(table[:, 0], path, "frame number", linenos)
    ped = _as_int(table[:, 1], path, "pedestrian id", linenos)
    return frame, ped, table[:, [2, 4, 5, 7]]


def _read_vsp(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """UCY ``.vsp`` -> ``(video_frame (N,), ped_id (N,), pos_px (N, 2))``.

    A spline is a header ``N - Num of control points`` followed by N lines
    ``x y frame gaze - (2D point, m_id)``; ped ids count the splines from 1. An optional
    leading ``number of splines`` line is accepted; obstacle sections end the splines.
    """
    if not path.is_file():
        raise DataFileError(path, "file not found")
    with path.open() as fh:
        lines = fh.read().splitlines()
    frames: list[int] = []
    peds: list[int] = []
    pts: list[tuple[float, float]] = []
    i, n_lines, ped = 0, len(lines), 0
    while i < n_lines:
        text, _, comment = lines[i].partition(" - ")
        text = text.strip()
        if not text:
            i += 1
            continue
        fields = text.split()
        comment = comment.lower()
        if len(fields) != 1 or not fields[0].isdigit():
            raise DataFileError(
                path, f"expected a control-point count, got {lines[i].strip()!r}", line=i + 1
            )
        count = int(fields[0])
        if "obstacle" in comment:
            break  # students003 ends with line and cylinder obstacles: not trajectories
        if "control points" not in comment:
            i += 1  # the optional "number of splines" header
            continue
        ped += 1
        for j in range(i + 1, i + 1 + count):
            if j >= n_lines:
                raise DataFileError(
                    path, f"expected {count} control points, file ends", line=j + 1
                )
            parts = lines[j].partition(" - ")[0].split()
            if len(parts) != 4:
                raise DataFileError(
                    path, f"expected 4 numbers (x y frame gaze), got {len(parts)}", line=j + 1
                )
            try:
                x, y, f = float(parts[0]), float(parts[1]), float(parts[2])
            except ValueError:
                raise DataFileError(
                    path, f"expected 4 numbers (x y frame gaze), got {lines[j]!r}", line=j + 1
                ) from None
            if f != int(f):
                raise DataFileError(path, f"expected an integer frame, got {f}", line=j + 1)
            frames.append(int(f))
            peds.append(ped)
            pts.append((x, y))
        i += 1 + count
    if not frames:
        raise DataFileError(path, "expected at least one spline")
    return np.asarray(frames, np.int64), np.asarray(peds, np.int64), np.asarray(pts, float)


def interpolate_tracks(
    t_s: np.ndarray, ped_id: np.ndarray, pos_m: np.ndarray, dt_s: float = SIM_DT_S
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linearly interpolate every track onto the grid ``k * dt_s``.

    A track annotated from ``t0`` to ``t1`` gets every grid frame ``k`` with
    ``t0 <= k * dt_s <= t1`` (gaps between annotations are bridged linearly). Repeated
    annotation times of one track keep the first sample.

    Parameters
    ----------
    t_s : (N,) annotation times in seconds.
    ped_id : (N,) pedestrian ids.
    pos_m : (N, d) annotated values, each column interpolated alike (positions, and
        velocities where annotated).

    Returns
    -------
    ``(frame (M,), ped_id (M,), values (M, d))``, grouped by pedestrian.
    """
    order = np.lexsort((t_s, ped_id))
    t_s, ped_id, pos_m = t_s[order], ped_id[order], pos_m[order]
    starts = np.flatnonzero(np.r_[True, ped_id[1:] != ped_id[:-1]])
    ends = np.r_[starts[1:], len(ped_id)]
    out_f, out_p, out_x = [], [], []
    eps = 1e-9
    for a, b in zip(starts, ends, strict=True):
        t, p = t_s[a:b], pos_m[a:b]
        keep = np.r_[True, np.diff(t) > 0]
        t, p = t[keep], p[keep]
        k = np.arange(np.ceil(t[0] / dt_s - eps), np.floor(t[-1] / dt_s + eps) + 1)
        if k.size == 0:
            continue
        tk = k * dt_s
        out_f.append(k.astype(np.int64))
        out_p.append(np.full(k.size, ped_id[a], np.int64))
        out_x.append(np.column_stack([np.interp(tk, t, p[:, j]) for j in range(p.shape[1])]))
    if not out_f:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, pos_m.shape[1]))
    return np.concatenate(out_f), np.concatenate(out_p), np.concatenate(out_x)


def segment_velocity(t_s: np.ndarray, ped_id: np.ndarray, pos_m: np.ndarray) -> np.ndarray:
    """Velocity at each annotated point: that of the segment to the track's next point
    (forward difference ``(p[i+1] - p[i]) / (t[i+1] - t[i])``), the last point that of the
    segment that ends there, zero for a one-point track (the paper's UCY loader).

    ``t_s`` (N,), ``ped_id`` (N,), ``pos_m`` (N, 2) in any order -> (N, 2) m/s in that order.
    Repeated times of one track are skipped (their points get the next segment's velocity).
    """
    order = np.lexsort((t_s, ped_id))
    t, pid, p = t_s[order], ped_id[order], pos_m[order]
    vel = np.zeros_like(p, dtype=float)
    starts = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1]])
    ends = np.r_[starts[1:], pid.size]
    for a, b in zip(starts, ends, strict=True):
        if b - a < 2:
            continue
        dt = np.diff(t[a:b])
        seg = np.diff(p[a:b], axis=0) / np.where(dt > 0, dt, np.inf)[:, None]
        # a repeated time gives a zero-length segment: take the next real one
        good = np.flatnonzero(dt > 0)
        if good.size == 0:
            continue
        nxt = good[np.minimum(np.searchsorted(good, np.arange(dt.size)), good.size - 1)]
        seg = seg[nxt]
        vel[a:b - 1] = seg
        vel[b - 1] = seg[-1]
    out = np.empty_like(vel)
    out[order] = vel
    return out


@functools.lru_cache(maxsize=32)
def _load_raw(path: Path, name: str, kind: str, fps: float, vel_rule: str) -> Trajectories:
    """``vel_rule``: ``annotated`` (obsmat vx, vy / UCY segment velocities, interpolated),
    ``fd`` (finite differences of the interpolated positions)."""
    if kind == "eth":
        video_frame, ped, values = _read_obsmat(path)
        if vel_rule != "annotated":
            values = values[:, :2]
    else:
        video_frame, ped, px = _read_vsp(path)
        values = ucy_pixels_to_metres(px)
        if vel_rule == "annotated":
            values = np.column_stack([values, segment_velocity(video_frame / fps, ped, values)])
    frame, ped, values = interpolate_tracks(video_frame / fps, ped, values, SIM_DT_S)
    vel = values[:, 2:4] if values.shape[1] == 4 else None
    return make_trajectories(name, SIM_DT_S, frame, ped, values[:, :2], vel_mps=vel)


def load_scene(
    name: str,
    root: str | Path | None = None,
    *,
    seed: int = 0,
    video_fps: float | None = None,
    velocity: VelocitySource = "annotated",
) -> Trajectories:
    """Pedestrian tracks of a benchmark scene at 10 Hz.

    Parameters
    ----------
    name : ``eth``, ``hotel``, ``zara1``, ``zara2``, ``univ`` (raw annotations) or
        ``synthetic`` (:func:`planners.sim.synthetic.synthetic_scene` with ``seed``).
    root : dataset root (default :func:`planners.paths.dataset_root`).
    seed : seed of the synthetic scene (ignored for real scenes).
    video_fps : frame rate used to turn annotation frame numbers into seconds; default the
        scene's true rate (eth 15, hotel 25, UCY 25). ``video_fps=15`` for hotel reproduces
        the reference code's stretched time base.
    velocity : ``annotated`` (default, the paper's loader): the file's velocities for ETH and
        HOTEL ``obsmat.txt`` (at the scene's true frame rate only; with another
        ``video_fps`` they would not match the stretched positions: finite differences
        then), for UCY the velocity of the spline segment starting at each control point
        (:func:`segment_velocity`); both interpolated like the positions.
        ``annotated-ucy-fd`` (our earlier default): UCY velocities are finite differences
        of the interpolated positions. ``finite-difference``: finite differences for every
        scene.

    Returns
    -------
    :class:`Trajectories` with ``dt_s = 0.1``: frame ``k`` is ``k * 0.1`` s after video
    frame 0; every track is linearly interpolated between its annotations; velocities as
    ``velocity`` says. The result is cached and read-only.

    Raises
    ------
    ConfigError for an unknown scene; CrowdNavError when no dataset root is set;
    DataFileError for a missing or malformed file (with the line).
    """
    spec = scene_spec(name)
    if spec.kind == "synthetic":
        from planners.sim.synthetic import synthetic_scene

        return synthetic_scene(seed=seed)
    return load_spec(spec, root, video_fps=video_fps, velocity=velocity)


def load_spec(
    spec: SceneSpec,
    root: str | Path | None = None,
    *,
    video_fps: float | None = None,
    velocity: VelocitySource = "annotated",
) -> Trajectories:
    """:func:`load_scene` for a :class:`SceneSpec` with a raw file (eth or ucy kind)."""
    if spec.kind == "synthetic":
        raise CrowdNavError(f"scene {spec.name!r} has no raw file; use load_scene")
    if velocity not in VELOCITY_SOURCES:
        raise CrowdNavError(
            f"velocity must be one of {', '.join(VELOCITY_SOURCES)}, not {velocity!r}"
        )
    fps = float(spec.video_fps if video_fps is None else video_fps)
    if fps <= 0:
        raise CrowdNavError(f"video_fps must be positive, got {fps}")
    path = (resolve_root(root) / spec.raw_path).resolve()
    if velocity == "finite-difference" or (velocity == "annotated-ucy-fd" and spec.kind != "eth"):
        rule = "fd"
    elif spec.kind == "eth" and fps != float(spec.video_fps):
        rule = "fd"  # the file's velocities do not match a stretched time base
    else:
        rule = "annotated"
    return _load_raw(path, spec.name, spec.kind, fps, rule)


__all__: Sequence[str] = (
    "SGAN_DT_S",
    "SIM_DT_S",
    "UCY_HOMOGRAPHY",
    "VELOCITY_SOURCES",
    "apply_homography",
    "finite_difference_velocity",
    "fit_homography",
    "interpolate_tracks",
    "load_scene",
    "load_spec",
    "load_sgan_split",
    "make_trajectories",
    "resolve_root",
    "segment_velocity",
    "sgan_true_dt_s",
    "ucy_pixels_to_metres",
)
