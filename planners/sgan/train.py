"""Train the no-pooling Social-GAN generator on a leave-one-out split (CPU, minutes).

Data as in Social-GAN: windows of ``obs_len + pred_len`` (8 + 8) consecutive 0.4 s samples;
a pedestrian takes part in a window when it is present in all of its frames; a window with
fewer than ``min_peds`` (2, as the original loader's ``num_peds > min_ped=1``) such pedestrians
is dropped; windows start at every frame (skip 1). The model sees relative displacements
(the first observed one is 0).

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

from planners.errors import ConfigError, CrowdNavError
from planners.paths import repo_root
from planners.sgan.model import Generator, GeneratorConfig, n_parameters
from planners.types import Trajectories

CHECKPOINT_DIR = repo_root() / "planners" / "checkpoints"
RECORD_MD = CHECKPOINT_DIR / "RECORD.md"


@dataclass(frozen=True)
class Windows:
    """Fixed-length track windows grouped into scenes ("sequences" in Social-GAN).

    Attributes
    ----------
    traj_m : (N, obs_len + pred_len, 2) positions in metres, one row per pedestrian-window.
    seq_start : (S + 1,) int64 offsets: window ``s`` owns rows ``seq_start[s]:seq_start[s+1]``.
    obs_len : observed steps.
    """

    traj_m: np.ndarray
    seq_start: np.ndarray
    obs_len: int

    @property
    def n_seqs(self) -> int:
        return int(self.seq_start.shape[0] - 1)

    @property
    def n_tracks(self) -> int:
        return int(self.traj_m.shape[0])

    def select(self, seqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of windows ``seqs``: ``(traj (n, T, 2), group (n,) index into seqs)``."""
        lo, hi = self.seq_start[seqs], self.seq_start[seqs + 1]
        counts = hi - lo
        group = np.repeat(np.arange(seqs.shape[0]), counts)
        rows = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        return self.traj_m[rows], group


def make_windows(
    trajs: Sequence[Trajectories], *, obs_len: int = 8, pred_len: int = 8, min_peds: int = 2
) -> Windows:
    """Cut Social-GAN training windows out of tracks (one ``Trajectories`` per file).

    Frames are the files' sample indices (``frame_id // 10``); a pedestrian belongs to the
    window starting at frame ``f`` when it has a sample at every frame ``f .. f+T-1``.
    """
    seq_len = obs_len + pred_len
    chunks: list[np.ndarray] = []
    sizes: list[int] = []
    for tr in trajs:
        if tr.frame.size == 0:
            continue
        f0 = int(tr.frame.min())
        n_f = int(tr.frame.max()) - f0 + 1
        ids, col = np.unique(tr.ped_id, return_inverse=True)
        dense = np.full((n_f, ids.size, 2), np.nan)
        dense[tr.frame - f0, col] = tr.pos_m
        present = ~np.isnan(dense[..., 0])
        if n_f < seq_len:
            continue
        csum = np.concatenate([np.zeros((1, ids.size), int), np.cumsum(present, axis=0)])
        full = (csum[seq_len:] - csum[:-seq_len]) == seq_len  # (n_f - T + 1, P)
        for f in np.flatnonzero(full.sum(axis=1) >= min_peds):
            peds = np.flatnonzero(full[f])
            chunks.append(dense[f : f + seq_len, peds].transpose(1, 0, 2))
            sizes.append(peds.size)
    if not chunks:
        raise CrowdNavError(
            f"no windows of {seq_len} frames with >= {min_peds} pedestrians in the data"
        )
    traj = np.concatenate(chunks, axis=0)
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return Windows(traj, start, obs_len)


def load_windows(
    heldout: str, split: str, root: str | Path | None = None, **kw: Any
) -> Windows:
    """Windows of the Social-GAN split ``split`` of held-out scene ``heldout``."""
    from planners.sim.datasets import load_sgan_split

    return make_windows(load_sgan_split(heldout, split, root), **kw)


def to_model_inputs(traj_m: np.ndarray, obs_len: int) -> tuple[torch.Tensor, torch.Tensor,
                                                               torch.Tensor, torch.Tensor]:
    """(n, T, 2) windows -> time-major float32 (obs_rel, obs_last, pred_rel, pred_abs)."""
    t = torch.as_tensor(traj_m, dtype=torch.float32).transpose(0, 1)  # (T, n, 2)
    rel = torch.zeros_like(t)
    rel[1:] = t[1:] - t[:-1]
    return rel[:obs_len], t[obs_len - 1], rel[obs_len:], t[obs_len:]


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
    from planners.sgan.evaluate import evaluate_windows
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

