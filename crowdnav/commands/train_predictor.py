"""``crowdnav train predictor``: the project's own Social-GAN-style predictor.

``crowdnav train predictor --heldout SCENE [--steps N --seed S --out PATH --dataset-root PATH]``
trains the no-pooling Social-GAN generator on the held-out scene's Social-GAN train split
(:func:`planners.sgan.train.run_training`), evaluates it (best-of-20 ADE/FDE on val and test),
writes ``{'args', 'g_state', 'record'}`` and appends the record to
``planners/checkpoints/RECORD.md``. ``--eval-only`` evaluates instead (the official and the
project checkpoint, or ``--checkpoint PATH``).
"""

from __future__ import annotations

import argparse

from planners.types import SCENES

HELP = "Social-GAN generator (no pooling) for one held-out scene"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--heldout", required=True, choices=SCENES,
                   help="held-out scene: train on the other four, test on this one")
    p.add_argument("--steps", type=int, default=None, help="optimiser steps (default 1500)")
    p.add_argument("--seed", type=int, default=0, help="seed of data order, init and noise")
    p.add_argument("--batch-seqs", type=int, default=None,
                   help="windows (scenes) per step (default 32)")
    p.add_argument("--best-k", type=int, default=None,
                   help="samples of the variety loss (default 8; the paper uses 20)")
    p.add_argument("--lr", type=float, default=None, help="initial Adam learning rate (1e-3)")
    p.add_argument("--out", default=None,
                   help="checkpoint path (default planners/checkpoints/predictor_SCENE.pt)")
    p.add_argument("--dataset-root", default=None, help="ETH/UCY root holding sgan_splits/")
    p.add_argument("--record", default=None,
                   help="Markdown record to append to (default planners/checkpoints/RECORD.md)")
    p.add_argument("--no-record", action="store_true", help="do not append to the record")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--eval-only", action="store_true",
                   help="only evaluate (official + project checkpoints, or --checkpoint)")
    p.add_argument("--checkpoint", nargs="*", default=[], help="checkpoint(s) for --eval-only")
    p.add_argument("--models-root", default=None, help="official Social-GAN models root")



def run(args: argparse.Namespace) -> int:
    return _run_predictor(args)


def _run_predictor(args: argparse.Namespace) -> int:
    from planners.sgan import evaluate
    from planners.sgan.train import RECORD_MD, TrainConfig, run_training

    if args.eval_only:
        rows = evaluate.evaluate_table([args.heldout], checkpoints=args.checkpoint,
                                       dataset_root=args.dataset_root,
                                       models_root=args.models_root)
        print(evaluate.format_table(rows))
        return 0
    overrides = {k: v for k, v in (("steps", args.steps), ("batch_seqs", args.batch_seqs),
                                   ("best_k", args.best_k), ("lr", args.lr)) if v is not None}
    config = TrainConfig(seed=args.seed, **overrides)
    record_md = None if args.no_record else (args.record or RECORD_MD)
    argv = ["train", "predictor", "--heldout", args.heldout, "--seed", str(args.seed)]
    for flag, value in (("--steps", args.steps), ("--batch-seqs", args.batch_seqs),
                        ("--best-k", args.best_k), ("--lr", args.lr), ("--out", args.out),
                        ("--dataset-root", args.dataset_root)):
        if value is not None:
            argv += [flag, str(value)]
    out, record = run_training(args.heldout, config=config, out=args.out,
                               dataset_root=args.dataset_root, record_md=record_md,
                               progress=not args.no_progress, argv=argv)
    print(f"wrote {out}")
    for split, m in record["metrics"].items():
        print(f"{split}: ADE/FDE {m['ade_sgan']:.3f} / {m['fde_sgan']:.3f} m (best of 20, "
              f"per window); per ped {m['ade_ped']:.3f} / {m['fde_ped']:.3f} m")
    return 0
