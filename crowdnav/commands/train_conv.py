"""``crowdnav train conv``: the group-conv image predictor (G-MPC's baseline), one held-out scene.

``crowdnav train conv --heldout SCENE [--seed S --steps N --batch B --out DIR
--dataset-root PATH]`` trains on the other four scenes' group hull sequences
(:func:`planners.groupconv.train.train`) and writes ``group_conv_SCENE.{pt,md,csv,png}`` to
``--out`` (default ``planners/checkpoints``). A run takes ~5 min and is not resumable (rerun
it). ``--evaluate`` trains nothing: it prints, per held-out scene (``--heldout`` or all five),
the IoU of group-conv's predicted group spaces vs the true ones per horizon step, next to
``group-linear``'s shift, from the checkpoints in ``--out``.
"""

from __future__ import annotations

import argparse
import shlex

from crowdnav.commands.argtypes import positive_int

HELP = "group-conv image predictor (3D-conv encoder-decoder) for one held-out scene"
_SCENES = ("eth", "hotel", "univ", "zara1", "zara2")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--heldout", choices=_SCENES, default=None,
                   help="held-out scene: train on the other four (required unless --evaluate)")
    p.add_argument("--seed", type=int, default=0, help="seed of data split, order, init")
    p.add_argument("--steps", type=positive_int, default=1000, help="optimiser steps (1000)")
    p.add_argument("--batch", type=positive_int, default=32, help="sequences per step (32)")
    p.add_argument("--out", default=None,
                   help="folder of the checkpoints and records (default planners/checkpoints)")
    p.add_argument("--dataset-root", default=None, help="ETH/UCY root holding raw/")
    p.add_argument("--evaluate", action="store_true",
                   help="print the IoU table of the checkpoints in --out (no training)")
    p.add_argument("--sequences", type=positive_int, default=500,
                   help="held-out sequences evaluated (seeded subset; 500)")
    p.add_argument("--cache", default="out/groupconv-cache",
                   help="folder keeping each scene's extracted sequences (default "
                        "out/groupconv-cache; '' for none)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from planners.groupconv.predictor import CHECKPOINT_DIR

    out = args.out if args.out is not None else CHECKPOINT_DIR
    if args.evaluate:
        return _evaluate(args, out)
    if args.heldout is None:
        raise SystemExit("crowdnav train conv: --heldout SCENE is required (or --evaluate)")
    from planners.groupconv.train import TrainConfig, iou_table, train

    cfg = TrainConfig(heldout=args.heldout, seed=args.seed, steps=args.steps, batch=args.batch,
                      eval_sequences=args.sequences)
    argv = ["crowdnav", "train", "conv", "--heldout", args.heldout, "--seed", str(args.seed),
            "--steps", str(args.steps), "--batch", str(args.batch)]
    if args.out is not None:
        argv += ["--out", str(args.out)]
    result = train(cfg, out, root=args.dataset_root, progress=not args.no_progress,
                   command=shlex.join(argv), cache=args.cache or None)
    print(f"wrote {result.checkpoint} ({result.wall_s:.0f} s)")
    print(iou_table(result.metrics))
    return 0


def _evaluate(args: argparse.Namespace, out: object) -> int:
    import numpy as np

    from planners.groupconv.predictor import (
        GroupConvPredictor,
        checkpoint_path,
        load_checkpoint,
    )
    from planners.groupconv.train import evaluate_iou, iou_table, load_sequences

    scenes = [args.heldout] if args.heldout else list(_SCENES)
    for scene in scenes:
        net, meta = load_checkpoint(checkpoint_path(scene, out))  # type: ignore[arg-type]
        predictor = GroupConvPredictor(net)
        stride = int(meta.get("train", {}).get("stride_frames", 4))
        test = load_sequences([scene], predictor.grid, stride_frames=stride,
                              root=args.dataset_root, cache=args.cache or None)
        rng = np.random.default_rng(int(meta.get("train", {}).get("seed", 0)) + 1)
        pick = np.sort(rng.permutation(len(test))[: args.sequences])
        print(f"\n## held-out {scene} ({pick.size} of {len(test)} sequences)\n")
        print(iou_table(evaluate_iou(predictor, test.subset(pick))))
    return 0
