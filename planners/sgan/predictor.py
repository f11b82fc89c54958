"""Social-GAN as a :class:`planners.predictors.TrajectoryPredictor` (mean of 20 samples).

Time bases. The checkpoints were trained on 0.4 s samples. With ``resample=True`` (default) the
predictor takes the planner's history (e.g. 0.1 s spacing), reads it at 0.4 s spacing
(8 points = 2.8 s, i.e. ``history_steps = 29`` at 0.1 s), predicts enough 0.4 s steps to cover
the horizon and interpolates linearly back to the planner's step. ``resample=False`` is the
reference code's "paper mode" (REFERENCE.md section 4): the last 8 planner steps go in as if they
were 0.4 s apart and the predicted steps come out as planner steps, so a 0.1 s history is read
4x too slow and the forecast covers a quarter of the intended time. Kept only to reproduce the
paper; see ``docs/sgan.md``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from planners.errors import ConfigError, CrowdNavError
from planners.geometry.arrays import kernel_array
from planners.paths import ENV_SGAN, sgan_models_root
from planners.sgan.model import Generator, load_generator
from planners.sgan.numpy_model import NumpyGenerator
from planners.threads import ThreadLimit
from planners.types import SCENES

Source = Literal["auto", "official", "project"]
DEFAULT_SYNTHETIC_SCENE = "zara1"
"""Checkpoint used for scenes that are not one of the five ETH/UCY scenes."""


class SganPredictor:
    """Mean of ``n_samples`` Social-GAN samples for every entity, in one batched forward pass.

    Parameters
    ----------
    generator : a loaded :class:`~planners.sgan.model.Generator` (shared, not modified).
    n_samples : samples averaged per entity (20 in the paper).
    obs_len : observed points fed to the model (8).
    native_dt_s : the model's time step (0.4 s).
    resample : read the history at ``native_dt_s`` spacing and interpolate the forecast back to
        ``dt_s`` (True), or the reference's paper mode (False, see the module docstring).
    seed : seed of this predictor's own ``torch.Generator`` for the noise.
    planner_dt_s : the step ``history_steps`` is sized for (0.1 s).
    pad : how unknown (NaN) leading history is filled: ``"cv"`` extrapolates the first known
        velocity backwards, ``"repeat"`` repeats the first known point.
    num_threads : torch and BLAS threads during ``predict`` (1 suits a planner step, see
        :mod:`planners.threads`); None leaves them.
    backend : ``"numpy"`` (default): the generator evaluated by
        :class:`~planners.sgan.numpy_model.NumpyGenerator`, faster on a planner step's few
        tracks; ``"torch"``: the module itself. Same noise stream, same outputs to float32
        rounding.
    """

    def __init__(
        self,
        generator: Generator,
        *,
        n_samples: int = 20,
        obs_len: int = 8,
        native_dt_s: float = 0.4,
        resample: bool = True,
        seed: int = 0,
        planner_dt_s: float = 0.1,
        pad: Literal["cv", "repeat"] = "cv",
        num_threads: int | None = 1,
        backend: Literal["numpy", "torch"] = "numpy",
    ) -> None:
        if n_samples < 1 or obs_len < 2:
            raise ConfigError("n_samples must be >= 1 and obs_len >= 2")
        if native_dt_s <= 0 or planner_dt_s <= 0:
            raise ConfigError("time steps must be positive")
        if pad not in ("cv", "repeat"):
            raise ConfigError(f"pad must be 'cv' or 'repeat', not {pad!r}")
        if backend not in ("numpy", "torch"):
            raise ConfigError(f"backend must be 'numpy' or 'torch', not {backend!r}")
        self.generator = generator
        self.n_samples = n_samples
        self.obs_len = obs_len
        self.native_dt_s = native_dt_s
        self.resample = resample
        self.seed = seed
        self.planner_dt_s = planner_dt_s
        self.pad = pad
        self.num_threads = num_threads
        self.backend = backend
        self._numpy = NumpyGenerator(generator) if backend == "numpy" else None
        self._threads = ThreadLimit(num_threads)
        self.history_steps = (
            int(math.ceil((obs_len - 1) * native_dt_s / planner_dt_s - 1e-9)) + 1
            if resample else obs_len
        )
        self._torch_gen = torch.Generator().manual_seed(seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the noise stream (at ``seed``, default the constructor's)."""
        self._torch_gen.manual_seed(self.seed if seed is None else seed)

    # ------------------------------------------------------------------ predict
    def predict(self, history_m: np.ndarray, *, dt_s: float, horizon: int) -> np.ndarray:
        """Predict future positions.

        Parameters
        ----------
        history_m : (n, H, 2) past positions at ``dt_s`` spacing, oldest first, the last one is
            now; NaN where the track is not yet known (leading entries). Any H >= 1.
        dt_s : spacing of the history and of the returned forecast.
        horizon : number of future steps.

        Returns
        -------
        (n, horizon, 2) positions at ``dt_s, 2 dt_s, ...`` after now. Rows whose current
        position is NaN come back NaN.
        """
        h = np.asarray(history_m, dtype=float)
        if h.ndim != 3 or h.shape[2] != 2 or h.shape[1] < 1:
            raise ValueError(f"history_m must have shape (n, H>=1, 2), got {h.shape}")
        if dt_s <= 0 or horizon < 0:
            raise ValueError("dt_s must be positive and horizon >= 0")
        n = h.shape[0]
        out = np.full((n, horizon, 2), np.nan)
        ok = ~np.isnan(h[:, -1, :]).any(axis=1)
        if n == 0 or horizon == 0 or not ok.any():
            return out
        h = h[ok]
        if self.resample:
            stride = self.native_dt_s / dt_s
            n_native = int(math.ceil(horizon * dt_s / self.native_dt_s - 1e-9))
        else:
            stride = 1.0
            n_native = horizon
        obs = sample_history(h, self.obs_len, stride, pad=self.pad)  # (m, obs_len, 2)
        native = self._mean_forecast(obs, n_native)  # (m, n_native, 2)
        if self.resample:
            t_native = self.native_dt_s * np.arange(n_native + 1)
            t_out = dt_s * np.arange(1, horizon + 1)
            track = np.concatenate([obs[:, -1:, :], native], axis=1)  # (m, n_native + 1, 2)
            out[ok] = interp_tracks(track, t_native, t_out)
        else:
            out[ok] = native
        return out

    def _mean_forecast(self, obs: np.ndarray, steps: int) -> np.ndarray:
        """(m, obs_len, 2) positions -> (m, steps, 2) mean of n_samples forecasts.

        The encoder runs once per entity, the decoder on k x m rows (sample-major); "global"
        noise mixing: all entities of a sample share one noise vector, as in one SGAN scene.
        """
        m, k = obs.shape[0], self.n_samples
        t = np.ascontiguousarray(obs.transpose(1, 0, 2), dtype=np.float32)  # (T, m, 2)
        rel = np.zeros_like(t)
        rel[1:] = t[1:] - t[:-1]
        with self._threads:
            if self._numpy is None:  # the module, as it was before the numpy path
                with torch.inference_mode():
                    tt = torch.from_numpy(t)
                    pred_t = self.generator(torch.from_numpy(rel), samples=k, pred_len=steps,
                                            generator=self._torch_gen)
                    mean_t = pred_t.view(steps, k, m, 2).mean(dim=1)
                    pos_t = torch.cumsum(mean_t, dim=0) + tt[-1].unsqueeze(0)
                    return pos_t.transpose(0, 1).numpy().astype(float)
            pred = self._numpy(rel, samples=k, pred_len=steps, generator=self._torch_gen)
        mean_rel = pred.reshape(steps, k, m, 2).mean(axis=1)
        pos = np.cumsum(mean_rel, axis=0) + t[-1][None]
        return pos.transpose(1, 0, 2).astype(float)


def fill_leading(h: np.ndarray, *, pad: str = "cv", span: int = 1) -> np.ndarray:
    """Fill NaN entries before each row's first known point.

    Parameters
    ----------
    h : (n, H, 2) positions, NaN where unknown; the last point of every row is known.
    pad : ``"cv"``: back-extrapolate the velocity between the first known point and the one
        ``span`` steps later (or the last one, if closer); ``"repeat"``: repeat the first point.

    Returns
    -------
    (n, H, 2) without NaN. NaNs after the first known point are filled by carrying the
    previous point forward.
    """
    h = h.copy()
    known = ~np.isnan(h).any(axis=2)
    if known.all():
        return h
    n, H = known.shape
    rows = np.arange(n)
    first = np.argmax(known, axis=1)
    # carry forward interior gaps (rare: a lost track that came back)
    idx = np.where(known, np.arange(H), 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    inner = (~known) & (np.arange(H) > first[:, None])
    h[inner] = h[np.broadcast_to(rows[:, None], (n, H))[inner], idx[inner]]
    p0 = h[rows, first]
    if pad == "cv":
        j = np.minimum(first + span, H - 1)
        steps = np.maximum(j - first, 1)
        v = (h[rows, j] - p0) / steps[:, None]
    else:
        v = np.zeros_like(p0)
    back = first[:, None] - np.arange(H)[None, :]  # steps before the first point
    lead = back > 0
    fill = p0[:, None, :] - back[..., None] * v[:, None, :]
    h[lead] = fill[lead]
    return h


def sample_history(h: np.ndarray, obs_len: int, stride: float, *, pad: str = "cv") -> np.ndarray:
    """Read ``obs_len`` points ``stride`` history steps apart, ending now.

    Parameters
    ----------
    h : (n, H, 2) history, oldest first, the last point known; leading NaN allowed.
    stride : spacing of the returned points in history steps (4.0 for 0.4 s out of 0.1 s; may
        be fractional: linear interpolation).

    Returns
    -------
    (n, obs_len, 2) positions, oldest first. Where the request reaches before the history (or
    before a track's first known point), positions are padded as :func:`fill_leading`. With
    numba, one compiled pass per row does the padding and the reading (:func:`_sample_kernel`,
    the same numbers as :func:`fill_leading` and the interpolation below).
    """
    n, H, _ = h.shape
    need = int(math.ceil((obs_len - 1) * stride - 1e-9)) + 1
    if need > H:
        h = np.concatenate([np.full((n, need - H, 2), np.nan), h], axis=1)
        H = need
    span = max(1, int(round(stride)))
    q = (H - 1) - stride * np.arange(obs_len - 1, -1, -1)  # fractional indices, ascending
    i0 = np.clip(np.floor(q).astype(int), 0, H - 1)
    i1 = np.minimum(i0 + 1, H - 1)
    w = q - i0
    if _sample_compiled is not None:
        idx = np.stack([i0, i1]).astype(np.int64)
        return _sample_compiled(kernel_array(h), idx, np.stack([1.0 - w, w]), span, pad == "cv")
    h = fill_leading(h, pad=pad, span=span)
    w = w[None, :, None]
    return h[:, i0] * (1.0 - w) + h[:, i1] * w


def _sample_kernel(
    h: np.ndarray, idx: np.ndarray, weights: np.ndarray, span: int, cv: bool
) -> np.ndarray:  # pragma: no cover - compiled by numba; checked against the numpy path in tests
    """:func:`fill_leading` on each row of ``h`` (n, H, 2), then ``h[:, i0] * w0 + h[:, i1] *
    w1`` with ``idx = (i0, i1)`` (2, J) and ``weights = (w0, w1)`` (2, J), the indices and
    weights of :func:`sample_history` -> (n, J, 2)."""
    n, H = h.shape[0], h.shape[1]
    i0, i1, w0, w1 = idx[0], idx[1], weights[0], weights[1]
    out = np.empty((n, i0.shape[0], 2))
    row = np.empty((H, 2))
    for r in range(n):
        first = -1
        for t in range(H):
            row[t, 0] = h[r, t, 0]
            row[t, 1] = h[r, t, 1]
            if first < 0 and not (math.isnan(row[t, 0]) or math.isnan(row[t, 1])):
                first = t
        first = max(first, 0)
        last = 0
        for t in range(H):  # carry interior gaps forward from the last known point
            if not (math.isnan(h[r, t, 0]) or math.isnan(h[r, t, 1])):
                last = t
            elif t > first:
                row[t, 0] = h[r, last, 0]
                row[t, 1] = h[r, last, 1]
        vx = 0.0
        vy = 0.0
        if cv:
            j = min(first + span, H - 1)
            steps = max(j - first, 1)
            vx = (row[j, 0] - row[first, 0]) / steps
            vy = (row[j, 1] - row[first, 1]) / steps
        px = row[first, 0]
        py = row[first, 1]
        for t in range(first):
            back = first - t
            row[t, 0] = px - back * vx
            row[t, 1] = py - back * vy
        for o in range(i0.shape[0]):
            out[r, o, 0] = row[i0[o], 0] * w0[o] + row[i1[o], 0] * w1[o]
            out[r, o, 1] = row[i0[o], 1] * w0[o] + row[i1[o], 1] * w1[o]
    return out


_sample_compiled: Callable[..., np.ndarray] | None
try:  # compiled on first use (cached on disk); numpy otherwise
    import numba

    _sample_compiled = numba.njit(cache=True, nogil=True)(_sample_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _sample_compiled = None


def interp_tracks(track: np.ndarray, t_in: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Linear interpolation of (n, K, 2) positions at times ``t_in`` (K,) to ``t_out`` (J,)."""
    j = np.clip(np.searchsorted(t_in, t_out, side="right") - 1, 0, t_in.size - 2)
    w = ((t_out - t_in[j]) / (t_in[j + 1] - t_in[j]))[None, :, None]
    return track[:, j] * (1.0 - w) + track[:, j + 1] * w


# ---------------------------------------------------------------------- checkpoints / factory
def checkpoint_scene(scene: str) -> str:
    """The held-out scene whose checkpoint serves ``scene`` (synthetic scenes -> zara1)."""
    return scene if scene in SCENES else DEFAULT_SYNTHETIC_SCENE


def official_checkpoint(scene: str, pred_len: int = 8,
                        models_root: str | Path | None = None) -> Path | None:
    """``{models_root}/sgan-models/{scene}_{pred_len}_model.pt`` or None without a root."""
    root = sgan_models_root(models_root)
    if root is None:
        return None
    return Path(root) / "sgan-models" / f"{checkpoint_scene(scene)}_{pred_len}_model.pt"


def project_checkpoint(scene: str) -> Path:
    """The project's own ``planners/checkpoints/predictor_{scene}.pt``."""
    return Path(__file__).resolve().parents[1] / "checkpoints" / (
        f"predictor_{checkpoint_scene(scene)}.pt")


@functools.lru_cache(maxsize=32)
def _cached_generator(path: str, mtime_ns: int) -> Generator:
    return load_generator(path)


def cached_generator(path: str | Path) -> Generator:
    """:func:`load_generator` with a cache keyed by path and modification time."""
    p = Path(path).resolve()
    return _cached_generator(str(p), p.stat().st_mtime_ns)


def resolve_checkpoint(scene: str, *, source: Source = "auto", pred_len: int = 8,
                       models_root: str | Path | None = None) -> Path:
    """The checkpoint file for ``scene``: official first (``auto``), else the project's."""
    if source not in ("auto", "official", "project"):
        raise ConfigError(f"source must be auto, official or project, not {source!r}")
    tried: list[str] = []
    if source in ("auto", "official"):
        off = official_checkpoint(scene, pred_len, models_root)
        if off is not None and off.is_file():
            return off
        tried.append(str(off) if off is not None else
                     f"official models root (not set: ${ENV_SGAN} or ../shared/models/sgan)")
    if source in ("auto", "project"):
        proj = project_checkpoint(scene)
        if pred_len == 8 and proj.is_file():
            return proj
        tried.append(f"{proj}" + ("" if pred_len == 8 else " (project models have pred_len 8)"))
    raise CrowdNavError(
        f"no Social-GAN checkpoint for scene {scene!r} (source={source}, pred_len={pred_len}); "
        f"tried: {'; '.join(tried)}. Train one with `crowdnav train predictor --heldout "
        f"{checkpoint_scene(scene)}` or point {ENV_SGAN} at the official models"
    )


def make_sgan_predictor(
    scene: str,
    *,
    source: Source = "auto",
    pred_len: int = 8,
    models_root: str | Path | None = None,
    **kw: object,
) -> SganPredictor:
    """A :class:`SganPredictor` with the checkpoint of held-out scene ``scene``.

    ``source="auto"`` uses the official checkpoint when present, else the project's own;
    ``"official"`` / ``"project"`` insist on one. Other keywords go to :class:`SganPredictor`.
    Loaded generators are cached (shared between predictors).
    """
    path = resolve_checkpoint(scene, source=source, pred_len=pred_len, models_root=models_root)
    return SganPredictor(cached_generator(path), **kw)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- benchmark
def benchmark_predict(
    predictor: SganPredictor,
    *,
    n_entities: tuple[int, ...] = (3, 10, 30),
    horizon: int = 8,
    dt_s: float = 0.1,
    repeats: int = 50,
    seed: int = 0,
) -> dict[int, float]:
    """Median seconds of one ``predict`` call for each number of entities (random walkers)."""
    import time

    rng = np.random.default_rng(seed)
    result = {}
    for n in n_entities:
        v = rng.normal(0.0, 1.0, (n, 1, 2))
        t = dt_s * np.arange(-(predictor.history_steps - 1), 1)[None, :, None]
        hist = rng.uniform(0, 10, (n, 1, 2)) + v * t
        predictor.predict(hist, dt_s=dt_s, horizon=horizon)  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            predictor.predict(hist, dt_s=dt_s, horizon=horizon)
            times.append(time.perf_counter() - t0)
        result[n] = float(np.median(times))
    return result


def main(argv: list[str] | None = None) -> int:
    """``python -m planners.sgan.predictor [--scene S --source SRC --samples K]``: timings."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m planners.sgan.predictor",
                                     description="median predict() time per call")
    parser.add_argument("--scene", default="zara1")
    parser.add_argument("--source", default="auto", choices=("auto", "official", "project"))
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--entities", type=int, nargs="+", default=[3, 10, 30])
    args = parser.parse_args(argv)
    for resample in (True, False):
        pred = make_sgan_predictor(args.scene, source=args.source, n_samples=args.samples,
                                   resample=resample)
        res = benchmark_predict(pred, n_entities=tuple(args.entities), horizon=args.horizon,
                                repeats=args.repeats)
        mode = "resample" if resample else "paper"
        for n, s in res.items():
            print(f"{mode:8s} n={n:3d} samples={args.samples} horizon={args.horizon}: "
                  f"median {s * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
