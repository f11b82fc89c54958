"""Training and evaluation of group-conv, leave one scene out.

Data (:mod:`planners.groupconv.data`): the 16-frame hull sequences of the four scenes other
than the held-out one (every 4th frame as "now"); 5 % of them (random, seeded) are the
validation set; the held-out scene is read only for the final test metrics. Each training batch
rasterises its sequences afresh, rotated by a random angle and mirrored with probability 0.5
about the group's centre (the scenes' walking directions differ; the egg is symmetric about the
heading, so a mirrored sequence is a valid one).

Loss: binary cross-entropy of the 8 future images plus a soft-Dice term (1 - soft IoU), Adam,
learning rate decayed exponentially from ``lr`` to ``lr_final``. One run is short (1,000 steps:
about 3 CPU minutes on one thread), so it is not resumable: rerun it.

Metrics: IoU of the predicted polygons (threshold, largest blob, convex hull: what the MPC
scores) with the true future hulls, per horizon step, next to ``group-linear``'s shift of the
hull now by the group's mean velocity (:func:`evaluate_iou`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch.nn import functional

from planners.errors import ConfigError
from planners.predictors import shift_shapes
from planners.sim.datasets import load_scene

from .data import HISTORY, HORIZON, GroupSequences, group_sequences
from .iou import iou
from .model import ConvConfig, GroupConvNet
from .predictor import GroupConvPredictor, save_checkpoint
from .raster import Grid, rasterise

__all__ = ["SCENES", "TrainConfig", "batch_images", "evaluate_iou", "load_sequences", "loss_fn",
           "train"]

SCENES: tuple[str, ...] = ("eth", "hotel", "univ", "zara1", "zara2")


@dataclass(frozen=True)
class TrainConfig:
    """One leave-one-scene-out training run (stored in the checkpoint and its record)."""

    heldout: str
    seed: int = 0
    steps: int = 1000
    batch: int = 32
    lr: float = 2e-3
    lr_final: float = 2e-4
    stride_frames: int = 4
    val_fraction: float = 0.05
    log_every: int = 100
    threads: int = 1
    eval_sequences: int = 500
    dice_weight: float = 1.0

    def __post_init__(self) -> None:
        if self.heldout not in SCENES:
            raise ConfigError(f"heldout must be one of {', '.join(SCENES)}, not {self.heldout!r}")
        if min(self.steps, self.batch, self.stride_frames, self.log_every, self.threads) < 1:
            raise ConfigError("steps, batch, stride_frames, log_every and threads must be >= 1")
        if not 0 < self.val_fraction < 0.5 or not 0 < self.lr_final <= self.lr:
            raise ConfigError("need 0 < val_fraction < 0.5 and 0 < lr_final <= lr")

    @property
    def train_scenes(self) -> tuple[str, ...]:
        return tuple(s for s in SCENES if s != self.heldout)


def load_sequences(scenes: Sequence[str], grid: Grid, *, stride_frames: int = 4,
                   root: str | Path | None = None, cache: str | Path | None = None
                   ) -> GroupSequences:
    """The hull sequences of ``scenes`` (10 Hz raw annotations under ``root``).

    ``cache``: a folder where each scene's sequences are kept as
    ``sequences_<scene>_<stride>f_<size>px_<res>m.npz`` after the first extraction (the five
    runs of leave-one-out share them); None extracts afresh.
    """
    parts = []
    for s in scenes:
        path = None
        if cache is not None:
            name = f"sequences_{s}_{stride_frames}f_{grid.size_px}px_{grid.res_m:g}m.npz"
            path = Path(cache) / name
        if path is not None and path.is_file():
            parts.append(GroupSequences.load(path))
            continue
        seqs = group_sequences(load_scene(s, root), grid=grid, stride_frames=stride_frames)
        if path is not None:
            seqs.save(path)
        parts.append(seqs)
    return GroupSequences.concat(parts)


def batch_images(hulls_rel_m: np.ndarray, grid: Grid, rng: np.random.Generator | None = None
                 ) -> np.ndarray:
    """Rasterise sequences, optionally rotated and mirrored at random about their centre.

    Parameters
    ----------
    hulls_rel_m : (B, F, V, 2) hulls relative to each group's centre (m).
    grid : the pixel grid.
    rng : None for no augmentation, else the generator of the random rotation and mirror.

    Returns
    -------
    (B, F, S, S) bool images.
    """
    h = np.asarray(hulls_rel_m, dtype=float)
    if rng is not None:
        b = h.shape[0]
        th = rng.uniform(0.0, 2.0 * np.pi, b)
        c, s = np.cos(th), np.sin(th)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (B, 2, 2)
        mirror = np.where(rng.random(b) < 0.5, -1.0, 1.0)
        h = np.einsum("bij,bfvj->bfvi", rot, h * np.stack([mirror, np.ones(b)], -1)[:, None,
                                                                                     None])
    return rasterise(h, np.zeros(2), grid)


def loss_fn(logits: torch.Tensor, target: torch.Tensor, dice_weight: float = 1.0
            ) -> torch.Tensor:
    """BCE + ``dice_weight`` x (1 - soft IoU), both over (B, 1, K, S, S) images."""
    bce = functional.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits)
    dims = (1, 2, 3, 4)
    inter = (p * target).sum(dims)
    union = (p + target - p * target).sum(dims)
    soft_iou = (inter + 1.0) / (union + 1.0)
    return bce + dice_weight * (1.0 - soft_iou).mean()


def _tensors(images: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    x = torch.from_numpy(images[:, :HISTORY].astype(np.float32))[:, None]
    y = torch.from_numpy(images[:, HISTORY:].astype(np.float32))[:, None]
    return x, y


def evaluate_iou(predictor: GroupConvPredictor, seqs: GroupSequences, *, dt_s: float = 0.1,
                 res_m: float = 0.05) -> pd.DataFrame:
    """IoU with the true future hulls, per horizon step: group-conv vs ``group-linear``.

    Parameters
    ----------
    predictor : the model under test.
    seqs : hull sequences (not augmented).
    dt_s : planner step (s).
    res_m : resolution of the IoU raster (m per pixel).

    Returns
    -------
    One row per step: ``step``, ``t_s``, ``iou_conv``, ``iou_linear`` (means), ``n``
    (sequences), ``empty_conv`` (share of steps where the model drew nothing; IoU 0 there).
    """
    n = len(seqs)
    past = seqs.hulls_m[:, :HISTORY].astype(float)
    truth = seqs.hulls_m[:, HISTORY:].astype(float)  # (N, K, V, 2)
    rows: list[dict[str, Any]] = []
    conv = np.zeros((n, HORIZON))
    empty = np.zeros((n, HORIZON), dtype=bool)
    lin = np.zeros((n, HORIZON))
    linear = shift_shapes(seqs.now_m.astype(float), seqs.vel_mps, dt_s=dt_s, horizon=HORIZON)
    for lo in range(0, n, 64):
        sl = slice(lo, min(lo + 64, n))
        m = sl.stop - sl.start
        polys, ok = predictor.forecast(past[sl], np.zeros((m, 2)))  # (K, m, V, 2)
        for k in range(HORIZON):
            conv[sl, k] = np.where(ok[:, k], iou(polys[k], truth[sl, k], res_m=res_m), 0.0)
            lin[sl, k] = iou(linear[k, sl], truth[sl, k], res_m=res_m)
        empty[sl] = ~ok
    for k in range(HORIZON):
        rows.append({"step": k + 1, "t_s": round((k + 1) * dt_s, 3),
                     "iou_conv": float(conv[:, k].mean()), "iou_linear": float(lin[:, k].mean()),
                     "n": n, "empty_conv": float(empty[:, k].mean())})
    return pd.DataFrame(rows)


def _lr(cfg: TrainConfig, step: int) -> float:
    frac = step / max(1, cfg.steps - 1)
    return cfg.lr * math.exp(frac * math.log(cfg.lr_final / cfg.lr))


@dataclass(frozen=True)
class TrainResult:
    """What a run wrote and measured."""

    checkpoint: Path
    curve: pd.DataFrame
    metrics: pd.DataFrame
    untrained: pd.DataFrame
    wall_s: float
    counts: dict[str, int]


def train(cfg: TrainConfig, out_dir: str | Path, *, root: str | Path | None = None,
          model: ConvConfig | None = None, progress: bool = True,
          command: str = "", cache: str | Path | None = None,
          sequences: tuple[GroupSequences, GroupSequences] | None = None) -> TrainResult:
    """Train the held-out-scene model; write checkpoint, curve CSV/PNG and record to ``out_dir``.

    ``out_dir/group_conv_<heldout>.{pt,md,csv,png}``. Returns the curve and the held-out
    metrics (also of an untrained network of the same seed, for comparison). ``sequences``:
    ``(train, test)`` sequences to use instead of the scenes' (tests).
    """
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    mconf = model if model is not None else ConvConfig()
    grid = Grid(mconf.size_px, mconf.res_m)
    if sequences is not None:
        data, test = sequences
    else:
        data = load_sequences(cfg.train_scenes, grid, stride_frames=cfg.stride_frames,
                              root=root, cache=cache)
        test = load_sequences([cfg.heldout], grid, stride_frames=cfg.stride_frames, root=root,
                              cache=cache)
    perm = rng.permutation(len(data))
    n_val = max(1, int(round(cfg.val_fraction * len(data))))
    val, tr = data.subset(perm[:n_val]), data.subset(perm[n_val:])
    val_x, val_y = _tensors(batch_images(val.hulls_m[:256], grid))
    old_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    net = GroupConvNet(mconf)
    untrained = GroupConvNet(mconf)
    untrained.load_state_dict(net.state_dict())
    untrained.eval()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    rows: list[dict[str, float]] = []
    window: list[float] = []
    try:
        bar = tqdm(range(cfg.steps), desc=f"group-conv {cfg.heldout}", disable=not progress)
        for step in bar:
            for group in opt.param_groups:
                group["lr"] = _lr(cfg, step)
            idx = rng.integers(0, len(tr), cfg.batch)
            x, y = _tensors(batch_images(tr.hulls_m[idx], grid, rng))
            loss = loss_fn(net(x), y, cfg.dice_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            window.append(loss.item())
            if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
                net.eval()
                with torch.inference_mode():
                    logits = net(val_x)
                    v_loss = float(loss_fn(logits, val_y, cfg.dice_weight))
                    occ = logits > 0
                    inter = (occ & (val_y > 0.5)).sum().item()
                    union = (occ | (val_y > 0.5)).sum().item()
                net.train()
                rows.append({"step": step + 1, "train_loss": float(np.mean(window)),
                             "val_loss": v_loss, "val_pixel_iou": inter / max(union, 1),
                             "lr": _lr(cfg, step), "wall_s": time.perf_counter() - t_start})
                window = []
                bar.set_postfix(loss=f"{rows[-1]['train_loss']:.3f}", val=f"{v_loss:.3f}")
        net.eval()
        wall = time.perf_counter() - t_start
        rng_eval = np.random.default_rng(cfg.seed + 1)
        pick = np.sort(rng_eval.permutation(len(test))[: cfg.eval_sequences])
        test_eval = test.subset(pick)
        metrics = evaluate_iou(GroupConvPredictor(net), test_eval)
        base = evaluate_iou(GroupConvPredictor(untrained), test_eval)
    finally:
        torch.set_num_threads(old_threads)
    out = Path(out_dir)
    counts = {"train": len(tr), "val": len(val), "test": len(test), "test_eval": len(test_eval)}
    counts.update({f"train_{s}": int((tr.scene == s).sum()) for s in cfg.train_scenes})
    meta = {"train": asdict(cfg), "counts": counts, "wall_s": wall, "command": command,
            "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    ckpt = save_checkpoint(out / f"group_conv_{cfg.heldout}.pt", net,
                           json.loads(json.dumps(meta)))
    curve = pd.DataFrame(rows)
    curve.to_csv(out / f"group_conv_{cfg.heldout}_curve.csv", index=False)
    _plot(curve, out / f"group_conv_{cfg.heldout}_curve.png", cfg.heldout)
    result = TrainResult(ckpt, curve, metrics, base, wall, counts)
    (out / f"group_conv_{cfg.heldout}.md").write_text(record(cfg, result, meta))
    return result


def _plot(curve: pd.DataFrame, path: Path, scene: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(curve.step, curve.train_loss, label="train")
    ax[0].plot(curve.step, curve.val_loss, label="validation")
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("BCE + soft-Dice loss")
    ax[0].legend()
    ax[1].plot(curve.step, curve.val_pixel_iou)
    ax[1].set_xlabel("step")
    ax[1].set_ylabel("validation pixel IoU")
    fig.suptitle(f"group-conv, held-out {scene}")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def iou_table(metrics: pd.DataFrame) -> str:
    """A Markdown table of :func:`evaluate_iou`'s rows."""
    lines = ["| step | t (s) | IoU group-conv | IoU group-linear | model drew nothing |",
             "|---:|---:|---:|---:|---:|"]
    for r in metrics.itertuples():
        lines.append(f"| {r.step} | {r.t_s:.1f} | {r.iou_conv:.3f} | {r.iou_linear:.3f} | "
                     f"{r.empty_conv:.3f} |")
    lines.append(f"| mean | | {metrics.iou_conv.mean():.3f} | {metrics.iou_linear.mean():.3f} |"
                 f" {metrics.empty_conv.mean():.3f} |")
    return "\n".join(lines)


def record(cfg: TrainConfig, result: TrainResult, meta: dict[str, Any]) -> str:
    """The Markdown record written next to the checkpoint."""
    c = result.counts
    last = result.curve.iloc[-1]
    size_kb = result.checkpoint.stat().st_size / 1024
    split = ", ".join(f"{s} {c[f'train_{s}']}" for s in cfg.train_scenes)
    return f"""# group_conv_{cfg.heldout}.pt

Written by `{meta['command'] or 'planners.groupconv.train.train'}` on {meta['written']}.

- data: 16-frame group hull sequences (8 in, 8 out, 0.1 s apart) from the 10 Hz raw
  annotations, every {cfg.stride_frames}th frame as "now"; train scenes {split}
  ({c['train']} sequences), validation {c['val']} (5 % of the train scenes' sequences,
  seeded); held-out `{cfg.heldout}` ({c['test']} sequences, never trained on; {c['test_eval']}
  of them, seeded, for the IoU below)
- seed {cfg.seed}; {cfg.steps} steps of batch {cfg.batch}; Adam, lr {cfg.lr:g} -> {cfg.lr_final:g};
  torch threads {cfg.threads}; config `{json.dumps(asdict(cfg))}`
- wall time {result.wall_s:.0f} s (data, training and evaluation) on the 2-core CPU machine
- final: train loss {last.train_loss:.4f}, validation loss {last.val_loss:.4f}, validation
  pixel IoU {last.val_pixel_iou:.3f}
- checkpoint size {size_kb:.0f} KB; curve `group_conv_{cfg.heldout}_curve.png` (CSV beside it)

IoU of predicted vs true future group spaces on held-out `{cfg.heldout}` (polygons on a 0.05 m
raster; group-linear: the hull now shifted by the group's mean velocity):

{iou_table(result.metrics)}

An untrained network of the same seed scores a mean IoU of {result.untrained.iou_conv.mean():.3f}
on the same sequences.
"""
