"""``crowdnav train conv``: the training loop and its files, the command's errors."""

from __future__ import annotations

import csv

import numpy as np

from crowdnav.cli import main
from crowdnav.commands.train import TRAINERS
from planners.groupconv.predictor import load_checkpoint
from planners.groupconv.train import TrainConfig, train

from .walkers import walking_groups


def test_a_short_training_writes_checkpoint_curve_and_record(tmp_path):
    data, test = walking_groups(40, seed=1), walking_groups(6, seed=2)
    cfg = TrainConfig(heldout="hotel", steps=20, batch=4, log_every=10, eval_sequences=6)
    result = train(cfg, tmp_path, progress=False, command="crowdnav train conv --heldout hotel",
                   sequences=(data, test))
    assert result.counts["train"] + result.counts["val"] == 40
    assert result.counts["test"] == result.counts["test_eval"] == 6
    rows = list(csv.DictReader((tmp_path / "group_conv_hotel_curve.csv").open()))
    assert [int(r["step"]) for r in rows] == [10, 20]
    assert (tmp_path / "group_conv_hotel_curve.png").stat().st_size > 1000
    net, meta = load_checkpoint(tmp_path / "group_conv_hotel.pt")
    assert meta["train"]["steps"] == 20 and meta["train"]["heldout"] == "hotel"
    record = (tmp_path / "group_conv_hotel.md").read_text()
    assert "`crowdnav train conv --heldout hotel`" in record and "seed 0; 20 steps" in record
    assert list(result.metrics.step) == list(range(1, 9))
    assert np.all((result.metrics.iou_conv >= 0) & (result.metrics.iou_conv <= 1))


def test_conv_is_a_train_subcommand_and_needs_a_scene(capsys):
    assert TRAINERS["conv"] == "crowdnav.commands.train_conv"
    try:
        main(["train", "conv", "--no-progress"])
    except SystemExit as exc:
        assert "--heldout SCENE is required" in str(exc)
    else:
        raise AssertionError("no error without --heldout")


def test_evaluate_without_checkpoints_names_the_file(tmp_path, capsys):
    assert main(["train", "conv", "--evaluate", "--heldout", "eth", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "group_conv_eth.pt") in err and "crowdnav train conv" in err
