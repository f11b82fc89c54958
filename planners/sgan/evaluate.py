"""ADE / FDE of a Social-GAN generator on a held-out test split (best of 20, metres).

``python -m planners.sgan.evaluate --heldout eth [--checkpoint PATH ...]`` or
``crowdnav train predictor --heldout eth --eval-only``. With no checkpoint given it evaluates
the official ``sgan-models/{scene}_{pred_len}_model.pt`` (when present) and the project's
``planners/checkpoints/predictor_{scene}.pt``.

Two minima are reported: ``sgan`` takes, for each window (scene), the sample with the least
summed error over its pedestrians, as Social-GAN's ``evaluate_model.py``; ``ped`` takes the
best sample of each pedestrian separately (never larger); ``mean`` is the error of the mean of
the 20 samples, the point forecast the planners use. A ``cv`` row gives the constant-velocity
baseline (last observed displacement repeated) on the same windows.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from planners.sgan.model import Generator, load_generator, rel_to_abs
from planners.sgan.windows import Windows, load_windows, to_model_inputs

PAPER_ADE_FDE_8: dict[str, tuple[float, float]] = {
    "eth": (0.58, 1.13), "hotel": (0.36, 0.71), "univ": (0.33, 0.70),
    "zara1": (0.21, 0.42), "zara2": (0.21, 0.42),
}
"""Social-GAN's published SGAN-20V-20 ADE/FDE for pred_len 8 (Gupta et al. 2018, Table 1)."""


def evaluate_windows(
    model: Generator,
    windows: Windows,
    *,
    n_samples: int = 20,
    seed: int = 0,
    chunk_seqs: int = 64,
    threads: int = 1,
) -> dict[str, float]:
    """Best-of-``n_samples`` ADE and FDE of ``model`` on ``windows``.

    Returns
    -------
    dict with ``ade_sgan, fde_sgan`` (minimum per window), ``ade_ped, fde_ped`` (minimum per
    pedestrian), ``ade_mean, fde_mean`` (error of the mean of the samples: what the planners
    use), ``n_seqs``, ``n_tracks``; errors in metres, averaged over tracks and steps.
    """
    k = n_samples
    gen = torch.Generator().manual_seed(seed)
    sums = dict.fromkeys(("ade_sgan", "fde_sgan", "ade_ped", "fde_ped", "ade_mean", "fde_mean"),
                         0.0)
    pred_len = windows.traj_m.shape[1] - windows.obs_len
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.inference_mode():
            for lo in range(0, windows.n_seqs, chunk_seqs):
                seqs = np.arange(lo, min(lo + chunk_seqs, windows.n_seqs))
                traj, group_np = windows.select(seqs)
                obs_rel, last, _, true_abs = to_model_inputs(traj, windows.obs_len)
                n, s = traj.shape[0], len(seqs)
                group = torch.as_tensor(group_np)
                rel = model(obs_rel, samples=k, group=group, n_groups=s, pred_len=pred_len,
                            generator=gen)
                pos = rel_to_abs(rel, last.repeat(k, 1)).view(pred_len, k, n, 2)
                dist = torch.linalg.vector_norm(pos - true_abs.unsqueeze(1), dim=-1)  # (T,k,n)
                mean_err = torch.linalg.vector_norm(pos.mean(dim=1) - true_abs, dim=-1)  # (T, n)
                sums["ade_mean"] += float(mean_err.sum())
                sums["fde_mean"] += float(mean_err[-1].sum())
                ade = dist.sum(dim=0)  # (k, n)
                fde = dist[-1]
                for name, e in (("ade", ade), ("fde", fde)):
                    per_seq = torch.zeros(k, s, dtype=e.dtype).index_add_(1, group, e)
                    sums[f"{name}_sgan"] += float(per_seq.min(dim=0).values.sum())
                    sums[f"{name}_ped"] += float(e.min(dim=0).values.sum())
    finally:
        torch.set_num_threads(old)
    n_tr = windows.n_tracks
    return {
        "ade_sgan": sums["ade_sgan"] / (n_tr * pred_len),
        "fde_sgan": sums["fde_sgan"] / n_tr,
        "ade_ped": sums["ade_ped"] / (n_tr * pred_len),
        "fde_ped": sums["fde_ped"] / n_tr,
        "ade_mean": sums["ade_mean"] / (n_tr * pred_len),
        "fde_mean": sums["fde_mean"] / n_tr,
        "n_seqs": windows.n_seqs,
        "n_tracks": n_tr,
    }


def evaluate_constant_velocity(windows: Windows) -> dict[str, float]:
    """ADE / FDE of repeating the last observed displacement (one deterministic "sample")."""
    traj = windows.traj_m
    o = windows.obs_len
    pred_len = traj.shape[1] - o
    step = traj[:, o - 1] - traj[:, o - 2]
    pred = traj[:, o - 1, None] + step[:, None] * np.arange(1, pred_len + 1)[None, :, None]
    err = np.linalg.norm(pred - traj[:, o:], axis=-1)  # (n, T)
    ade, fde = float(err.mean()), float(err[:, -1].mean())
    return {"ade_sgan": ade, "fde_sgan": fde, "ade_ped": ade, "fde_ped": fde, "ade_mean": ade,
            "fde_mean": fde, "n_seqs": windows.n_seqs, "n_tracks": windows.n_tracks}


def default_checkpoints(heldout: str, pred_len: int = 8,
                        models_root: str | Path | None = None) -> dict[str, Path]:
    """``{'official': ..., 'project': ...}`` for the checkpoints that exist."""
    from planners.sgan.predictor import official_checkpoint, project_checkpoint

    found = {}
    off = official_checkpoint(heldout, pred_len, models_root)
    if off is not None and off.is_file():
        found["official"] = off
    proj = project_checkpoint(heldout)
    if pred_len == 8 and proj.is_file():
        found["project"] = proj
    return found


def evaluate_table(
    heldouts: Sequence[str],
    *,
    checkpoints: Sequence[str | Path] = (),
    dataset_root: str | Path | None = None,
    models_root: str | Path | None = None,
    n_samples: int = 20,
    seed: int = 0,
    pred_len: int = 8,
    constant_velocity: bool = True,
) -> list[dict[str, Any]]:
    """One row per (held-out scene, checkpoint): label, path and the metrics.

    With ``constant_velocity`` a ``cv`` row per scene gives the constant-velocity baseline.
    """
    rows = []
    for scene in heldouts:
        windows = load_windows(scene, "test", dataset_root, pred_len=pred_len)
        cks = ({Path(c).stem: Path(c) for c in checkpoints} if checkpoints
               else default_checkpoints(scene, pred_len, models_root))
        for label, path in cks.items():
            model = load_generator(path)
            m = evaluate_windows(model, windows, n_samples=n_samples, seed=seed)
            paper = PAPER_ADE_FDE_8.get(scene) if pred_len == 8 else None
            rows.append({"heldout": scene, "source": label, "checkpoint": str(path), **m,
                         "paper_ade": paper[0] if paper else float("nan"),
                         "paper_fde": paper[1] if paper else float("nan")})
        if constant_velocity:
            rows.append({"heldout": scene, "source": "cv", "checkpoint": "",
                         **evaluate_constant_velocity(windows), "paper_ade": float("nan"),
                         "paper_fde": float("nan")})
    return rows


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown table of :func:`evaluate_table` rows."""
    out = ["| held-out | source | ADE | FDE | ADE (per ped) | FDE (per ped) | ADE (mean) "
           "| FDE (mean) | paper ADE/FDE | tracks |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['heldout']} | {r['source']} | {r['ade_sgan']:.3f} | {r['fde_sgan']:.3f} "
            f"| {r['ade_ped']:.3f} | {r['fde_ped']:.3f} | {r['ade_mean']:.3f} "
            f"| {r['fde_mean']:.3f} | {r['paper_ade']:.2f}/"
            f"{r['paper_fde']:.2f} | {r['n_tracks']} |"
        )
    return "\n".join(out)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from planners.types import SCENES

    parser.add_argument("--heldout", nargs="+", choices=SCENES, default=list(SCENES),
                        help="held-out scene(s) to evaluate (default: all five)")
    parser.add_argument("--checkpoint", nargs="*", default=[],
                        help="checkpoint file(s); default: official + project for each scene")
    parser.add_argument("--dataset-root", default=None, help="ETH/UCY root (sgan_splits/)")
    parser.add_argument("--models-root", default=None, help="official Social-GAN models root")
    parser.add_argument("--samples", type=int, default=20, help="best of N samples (20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pred-len", type=int, default=8, choices=(8, 12),
                        help="official models: 8 or 12 predicted steps (project models: 8)")


def run(args: argparse.Namespace) -> int:
    heldouts = args.heldout if isinstance(args.heldout, list) else [args.heldout]
    rows = evaluate_table(heldouts, checkpoints=args.checkpoint or (),
                          dataset_root=args.dataset_root, models_root=args.models_root,
                          n_samples=args.samples, seed=args.seed, pred_len=args.pred_len)
    print(format_table(rows))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m planners.sgan.evaluate",
                                     description=__doc__.splitlines()[0])
    add_arguments(parser)
    from planners.errors import CrowdNavError

    args = parser.parse_args(argv)
    try:
        return run(args)
    except CrowdNavError as exc:
        print(f"evaluate: error: {exc}")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
