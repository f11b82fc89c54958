"""Train the no-pooling Social-GAN generator on a leave-one-out split (CPU, minutes).

Data as in Social-GAN (:mod:`planners.sgan.windows`): windows of ``obs_len + pred_len``
(8 + 8) consecutive 0.4 s samples; a pedestrian takes part in a window when it is present in
all of its frames; a window with fewer than ``min_peds`` (2, as the original loader's
``num_peds > min_ped=1``) such pedestrians is dropped; windows start at every frame (skip 1).
The model sees relative displacements (the first observed one is 0).

Loss: the variety loss only (best of ``best_k`` samples of the squared displacement error,
minimised per window over the samples, as the original ``g_step``); there is no discriminator,
so this is the "20V" generator without the adversarial term. Adam, gradient clipping 2.0.
See ``docs/sgan.md`` for the choices and the training record of each committed checkpoint.
"""

from __future__ import annotations

import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from planners.errors import ConfigError
from planners.paths import repo_root
from planners.sgan.evaluate import evaluate_windows
from planners.sgan.model import Generator, GeneratorConfig, n_parameters
from planners.sgan.windows import Windows, load_windows, make_windows, to_model_inputs

CHECKPOINT_DIR = repo_root() / "planners" / "checkpoints"
RECORD_MD = CHECKPOINT_DIR / "RECORD.md"


@dataclass(frozen=True)
class TrainConfig:
    """Training options (defaults sized for a few CPU minutes)."""

    steps: int = 1500
    batch_seqs: int = 32
    best_k: int = 8
    lr: float = 1e-3
    lr_final: float = 1e-4
    clip_norm: float = 2.0
    seed: int = 0
    obs_len: int = 8
    pred_len: int = 8
    min_peds: int = 2
    threads: int = 1

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_seqs < 1 or self.best_k < 1:
            raise ConfigError("steps, batch_seqs and best_k must be >= 1")
        if not (self.lr > 0 and self.lr_final > 0):
            raise ConfigError("learning rates must be positive")


def variety_loss(
    pred_rel: torch.Tensor, true_rel: torch.Tensor, group: torch.Tensor, n_groups: int, k: int
) -> torch.Tensor:
    """Best-of-k squared displacement error, minimised per window.

    Parameters
    ----------
    pred_rel : (T, k * n, 2) predictions, sample-major (rows ``j * n .. (j+1) * n`` = sample j).
    true_rel : (T, n, 2) ground-truth displacements.
    group : (n,) window index of each track; n_groups windows.
    k : samples.

    Returns
    -------
    scalar: sum over windows of min over samples of the window's summed error, divided by
    ``n * T`` (the original's normalisation).
    """
    t, n = true_rel.shape[0], true_rel.shape[1]
    err = ((pred_rel.view(t, k, n, 2) - true_rel.unsqueeze(1)) ** 2).sum(dim=(0, 3))  # (k, n)
    per_seq = torch.zeros(k, n_groups, dtype=err.dtype).index_add_(1, group, err)
    return per_seq.min(dim=0).values.sum() / (n * t)


def train_generator(
    windows: Windows,
    config: TrainConfig,
    *,
    gen_config: GeneratorConfig | None = None,
    progress: bool = True,
) -> tuple[Generator, list[float]]:
    """Train a fresh generator on ``windows``; returns it (eval mode) and the loss per step."""
    cfg = config
    old_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        torch_gen = torch.Generator().manual_seed(cfg.seed)
        rng = np.random.default_rng(cfg.seed)
        gcfg = gen_config or GeneratorConfig(obs_len=cfg.obs_len, pred_len=cfg.pred_len)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)  # parameter init only, inside a forked RNG state
            model = Generator(gcfg)
        model.train()
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        gamma = (cfg.lr_final / cfg.lr) ** (1.0 / max(1, cfg.steps - 1))
        sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma)
        losses: list[float] = []
        k = cfg.best_k
        bar = tqdm(range(cfg.steps), desc="train predictor", disable=not progress,
                   mininterval=2.0)
        for _ in bar:
            seqs = rng.choice(windows.n_seqs, size=min(cfg.batch_seqs, windows.n_seqs),
                              replace=False)
            traj, group_np = windows.select(seqs)
            obs_rel, _, pred_rel, _ = to_model_inputs(traj, cfg.obs_len)
            n = traj.shape[0]
            group = torch.as_tensor(group_np)
            out = model(obs_rel, samples=k, group=group, n_groups=len(seqs),
                        pred_len=cfg.pred_len, generator=torch_gen)
            loss = variety_loss(out, pred_rel, group, len(seqs), k)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip_norm)
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            if len(losses) % 50 == 0:
                bar.set_postfix(loss=f"{np.mean(losses[-50:]):.4f}", n=n)
        model.eval()
        return model, losses
    finally:
        torch.set_num_threads(old_threads)


def save_checkpoint(
    path: str | Path, model: Generator, *, record: dict[str, Any], extra_args: dict[str, Any]
) -> Path:
    """Write ``{'args', 'g_state', 'record'}`` (readable with ``weights_only=True``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    args = {**model.config.to_args(), **extra_args}
    state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    torch.save({"args": args, "g_state": state, "record": record}, path)
    return path


def append_record_md(path: str | Path, record: dict[str, Any]) -> None:
    """Append one checkpoint's record as a Markdown section."""
    path = Path(path)
    new = not path.exists()
    m = record.get("metrics", {})
    lines = []
    if new:
        lines += ["# Project-trained Social-GAN generators (no pooling)", "",
                  "Written by `crowdnav train predictor`; one section per run. Metrics: "
                  "best-of-20 ADE/FDE in metres on the Social-GAN test split of the held-out "
                  "scene (`sgan`: minimum per window, as Social-GAN's evaluate_model.py; `ped`: "
                  "minimum per pedestrian).", ""]
    lines += [
        f"## {Path(record['checkpoint']).name} ({record['created_utc']})", "",
        f"- command: `{record['command']}`",
        f"- data: Social-GAN split `{record['heldout']}` train ({record['train_files']} files, "
        f"{record['train_windows']} windows, {record['train_tracks']} tracks); "
        f"dataset root `{record['dataset_root']}`",
        f"- training: {record['train_config']}",
        f"- parameters: {record['n_parameters']}; wall time {record['wall_s']:.0f} s; "
        f"loss first/last 50 steps {record['loss_first']:.4f} / {record['loss_last']:.4f}",
    ]
    for split in ("val", "test"):
        if split in m:
            s = m[split]
            lines.append(
                f"- {split}: ADE/FDE (sgan) {s['ade_sgan']:.3f} / {s['fde_sgan']:.3f} m, "
                f"(ped) {s['ade_ped']:.3f} / {s['fde_ped']:.3f} m over {s['n_tracks']} tracks"
            )
    lines.append("")
    with path.open("a") as fh:
        fh.write("\n".join(lines) + "\n")


def run_training(
    heldout: str,
    *,
    config: TrainConfig,
    out: str | Path | None = None,
    dataset_root: str | Path | None = None,
    record_md: str | Path | None = RECORD_MD,
    evaluate: bool = True,
    progress: bool = True,
    argv: Sequence[str] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Train on the ``heldout`` split, evaluate on val/test, write the checkpoint and record."""
    from planners.sim.datasets import load_sgan_split, resolve_root

    root = resolve_root(dataset_root)
    files = load_sgan_split(heldout, "train", root)
    windows = make_windows(files, obs_len=config.obs_len, pred_len=config.pred_len,
                           min_peds=config.min_peds)
    out = Path(out) if out is not None else CHECKPOINT_DIR / f"predictor_{heldout}.pt"
    t0 = time.perf_counter()
    model, losses = train_generator(windows, config, progress=progress)
    wall = time.perf_counter() - t0
    metrics: dict[str, Any] = {}
    if evaluate:
        for split in ("val", "test"):
            w = load_windows(heldout, split, root, obs_len=config.obs_len,
                             pred_len=config.pred_len)
            metrics[split] = evaluate_windows(model, w, n_samples=20, seed=config.seed)
    head = min(50, len(losses))
    record = {
        "checkpoint": str(out),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": "crowdnav " + shlex.join(list(argv if argv is not None else sys.argv[1:])),
        "heldout": heldout,
        "split": f"sgan_splits/{heldout}/train",
        "dataset_root": str(root),
        "train_files": len(files),
        "train_windows": windows.n_seqs,
        "train_tracks": windows.n_tracks,
        "train_config": asdict(config),
        "seed": config.seed,
        "steps": config.steps,
        "n_parameters": n_parameters(model),
        "wall_s": wall,
        "loss_first": float(np.mean(losses[:head])),
        "loss_last": float(np.mean(losses[-head:])),
        "metrics": metrics,
        "torch": str(torch.__version__),
    }
    extra = {"dataset_name": heldout, "best_k": config.best_k, "num_iterations": config.steps,
             "g_learning_rate": config.lr, "batch_size": config.batch_seqs,
             "source": "crowdnav-study"}
    save_checkpoint(out, model, record=record, extra_args=extra)
    if record_md is not None:
        append_record_md(record_md, record)
    return out, record

