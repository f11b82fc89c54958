"""``crowdnav train rl``: a tiny training, its resume, curve and held-out evaluation."""

from __future__ import annotations

import csv

import torch

from crowdnav.cli import main


def test_train_resume_and_evaluate(tmp_path, capsys):
    out = tmp_path / "rl"
    common = ["train", "rl", "--envs", "4", "--out", str(out), "--no-progress"]
    assert main([*common, "--steps", "256", "--seed", "3"]) == 0
    first = torch.load(out / "last.pt", weights_only=True)
    assert first["env_steps"] == 256 and first["update"] == 1
    with (out / "curve.csv").open("a") as f:  # a row written after the checkpoint (a crash)
        f.write("2,512,9.9,1,1,0,0,1,1,0,0,0,0\n")
    assert main([*common, "--steps", "512", "--resume", "--p-invisible", "0.6"]) == 0
    second = torch.load(out / "last.pt", weights_only=True)
    assert second["env_steps"] == 512 and second["update"] == 2
    assert second["train_config"]["seed"] == 3  # the stored config is reused ...
    assert first["train_config"]["env"]["scenario"]["p_robot_invisible"] == 0.3
    assert second["train_config"]["env"]["scenario"]["p_robot_invisible"] == 0.6  # ... or set
    # episode counters go on from the checkpoint (no held-over seed is replayed)
    assert all(b >= a for a, b in zip(first["episode_counters"], second["episode_counters"],
                                      strict=True))
    rows = list(csv.DictReader((out / "curve.csv").open()))
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert [int(r["env_steps"]) for r in rows] == [256, 512]
    assert (out / "curve.png").stat().st_size > 1000
    capsys.readouterr()
    assert main(["train", "rl", "--eval", "--checkpoint", str(out / "last.pt"),
                 "--episodes", "4"]) == 0
    printed = capsys.readouterr().out
    assert "success" in printed and "(4 held-out episodes)" in printed


def test_resume_without_a_checkpoint_names_the_file(tmp_path, capsys):
    assert main(["train", "rl", "--resume", "--out", str(tmp_path), "--no-progress"]) == 2
    assert str(tmp_path / "last.pt") in capsys.readouterr().err
