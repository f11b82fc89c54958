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
    assert main([*common, "--steps", "512", "--resume", "--p-invisible", "0.6",
                 "--zone-regress", "--near-speed-weight", "0.2"]) == 0
    second = torch.load(out / "last.pt", weights_only=True)
    assert second["env_steps"] == 512 and second["update"] == 2
    assert second["train_config"]["seed"] == 3  # the stored config is reused ...
    assert first["train_config"]["env"]["scenario"]["p_robot_invisible"] == 0.3
    assert second["train_config"]["env"]["scenario"]["p_robot_invisible"] == 0.6  # ... or set
    assert not first["env_config"]["reward"]["zone_keeps_regress"]
    assert second["env_config"]["reward"]["zone_keeps_regress"]
    assert (first["env_config"]["reward"]["near_speed_weight"],
            second["env_config"]["reward"]["near_speed_weight"]) == (0.0, 0.2)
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


def test_resume_from_a_checkpoint_copied_without_its_curve(tmp_path):
    """A training state copied alone into a new folder (planners/checkpoints/training/README.md)
    resumes with a new curve: a header, then the rows after the checkpoint, and its plot."""
    import shutil

    a, b = tmp_path / "a", tmp_path / "b"
    common = ["train", "rl", "--envs", "4", "--no-progress"]
    assert main([*common, "--out", str(a), "--steps", "256", "--seed", "3"]) == 0
    b.mkdir()
    shutil.copy(a / "last.pt", b / "last.pt")
    assert main([*common, "--out", str(b), "--steps", "512", "--resume"]) == 0
    rows = list(csv.DictReader((b / "curve.csv").open()))
    assert [(r["update"], r["env_steps"]) for r in rows] == [("2", "512")]
    assert (b / "curve.png").stat().st_size > 1000


def test_resume_without_a_checkpoint_names_the_file(tmp_path, capsys):
    assert main(["train", "rl", "--resume", "--out", str(tmp_path), "--no-progress"]) == 2
    assert str(tmp_path / "last.pt") in capsys.readouterr().err


def test_validation_rows_and_best_checkpoint(tmp_path):
    from planners.rl.env import EVAL_STREAM, TRAIN_STREAM, VALIDATION_STREAM
    from planners.rl.train import TrainConfig, train

    assert len({TRAIN_STREAM, EVAL_STREAM, VALIDATION_STREAM}) == 3
    out = tmp_path / "rl"
    config = TrainConfig(steps=512, seed=1, n_envs=4, validate_every=1, validate_episodes=4)
    train(config, out, progress=False)
    rows = list(csv.DictReader((out / "validation.csv").open()))
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert all(float(r["episodes"]) == 4 for r in rows)
    best = max(rows, key=lambda r: (float(r["success"]), -float(r["collision"])))
    kept = torch.load(out / "best_val.pt", weights_only=True)
    # best_val.pt is the update of the best row (the first of equal ones)
    assert kept["update"] == int(best["update"])
    # the best score is carried over a resume (a worse validation does not overwrite it)
    last = torch.load(out / "last.pt", weights_only=True)
    assert last["best_val"] == [float(best["success"]), -float(best["collision"])]
    train(TrainConfig(steps=768, seed=1, n_envs=4), out, resume=True, progress=False)
    rows = list(csv.DictReader((out / "validation.csv").open()))
    assert [int(r["update"]) for r in rows] == [1, 2, 3]
    assert sorted(p.name for p in out.glob("val_*.pt")) == ["val_1.pt", "val_2.pt", "val_3.pt"]


def test_resume_validating_in_another_crowd(tmp_path):
    """``--validate-p-invisible`` on a resume: the rows say which crowd they were validated
    in (an older file without that column gets it, with the stored value), and best_val.pt's
    choice starts again (scores of another crowd do not compare)."""
    out = tmp_path / "rl"
    common = ["train", "rl", "--envs", "4", "--out", str(out), "--no-progress",
              "--validate-every", "1"]
    assert main([*common, "--steps", "256", "--seed", "2"]) == 0
    path = out / "validation.csv"
    rows = list(csv.reader(path.open()))
    assert rows[0][-2:] == ["p_invisible", "path_ratio"] and rows[1][-2] == "0.3"
    with path.open("w", newline="") as f:  # as written before the two columns existed
        csv.writer(f).writerows([r[:-2] for r in rows])
    first = torch.load(out / "last.pt", weights_only=True)
    assert first["best_val"] is not None
    (out / "best_val.pt").unlink()
    assert main([*common, "--steps", "512", "--resume", "--validate-p-invisible", "1"]) == 0
    rows = list(csv.DictReader(path.open()))
    assert [(r["update"], r["p_invisible"]) for r in rows] == [("1", "0.3"), ("2", "1")]
    ratio = rows[1]["path_ratio"]  # measured now (nan: no success), not back then
    assert rows[0]["path_ratio"] == "" and (ratio == "nan" or float(ratio) >= 1.0)
    # the first validation in the new crowd is the best so far, whatever it scored
    assert torch.load(out / "best_val.pt", weights_only=True)["update"] == 2
    second = torch.load(out / "last.pt", weights_only=True)
    assert second["train_config"]["validate_p_invisible"] == 1.0
    assert second["best_val"] == [float(rows[1]["success"]), -float(rows[1]["collision"])]
    assert main([*common, "--steps", "768", "--resume", "--validate-p-invisible", "1.5"]) == 2


def test_field_run_from_a_checkpoint_stores_the_field_robot_and_its_camera(tmp_path, capsys):
    first = tmp_path / "base"
    assert main(["train", "rl", "--envs", "2", "--out", str(first), "--no-progress",
                 "--steps", "128"]) == 0
    out = tmp_path / "field"
    common = ["train", "rl", "--envs", "2", "--out", str(out), "--no-progress"]
    assert main([*common, "--steps", "128", "--field", "--init-from", str(first / "last.pt"),
                 "--camera-fov-deg", "70", "--camera-dropout", "0.2"]) == 0
    env = torch.load(out / "last.pt", weights_only=True)["train_config"]["env"]
    assert env["scenario"]["p_unicycle"] == 1.0
    assert tuple(env["scenario"]["v_max_mps"]) == (0.8, 0.8)
    assert env["tracker"]["fov_deg"] == 70.0 and env["tracker"]["p_dropout"] == 0.2
    assert env["tracker"]["noise_m"] == 0.05  # the rest: FIELD_CAMERA's
    capsys.readouterr()
    # the camera is part of the environment: a resumed run keeps it, a flag cannot change it
    assert main([*common, "--steps", "256", "--resume", "--camera-fov-deg", "60"]) == 2
    assert "--camera" in capsys.readouterr().err


def test_validation_rows_of_a_run_started_before_path_ratio_line_up(tmp_path):
    """A run written with ``p_invisible`` but before ``path_ratio`` (the issue-23 phases
    resumed) gets an empty ``path_ratio``; an unknown header is refused naming the file."""
    import pytest

    from planners.errors import ConfigError
    from planners.rl.train import VALIDATION_FIELDS, _upgrade_validation_csv

    path = tmp_path / "validation.csv"
    with path.open("w", newline="") as f:
        csv.writer(f).writerows([VALIDATION_FIELDS[:-1],
                                 ["25", "51200", "90.4", "0.74", "0.255", "0.005", "10.98",
                                  "200", "1"]])
    _upgrade_validation_csv(path, 0.3)
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0]) == list(VALIDATION_FIELDS)
    assert (rows[0]["p_invisible"], rows[0]["path_ratio"], rows[0]["success"]) == ("1", "", "0.74")
    path.write_text("update,success\n1,0.5\n")
    with pytest.raises(ConfigError, match="validation.csv"):
        _upgrade_validation_csv(path, 0.3)
