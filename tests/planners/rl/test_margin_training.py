"""``crowdnav train rl --margin-mix``: a tiny run in the issue-23 environment, warm-started,
validated on replay validation only, stopped by a signal and resumed (item 5's machinery)."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from crowdnav.cli import main
from planners.paths import benchmarks_root, dataset_root
from planners.rl.checkpoint import DEFAULT_CHECKPOINT
from planners.rl.train import crowd_config

needs_data = pytest.mark.skipif(
    dataset_root() is None or benchmarks_root() is None, reason="shared ETH/UCY data absent"
)


@needs_data
def test_margin_mix_run_validates_on_replay_and_resumes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rl"
    common = ["train", "rl", "--envs", "4", "--out", str(out), "--no-progress"]
    assert main([*common, "--steps", "512", "--seed", "2", "--margin-mix", "--validate-every",
                 "1", "--validate-episodes", "4", "--curriculum-steps", "1024",
                 "--init-from", str(DEFAULT_CHECKPOINT)]) == 0
    first = torch.load(out / "last.pt", weights_only=True)
    env = first["train_config"]["env"]
    assert env["mix"]["curriculum_steps"] == 1024 and env["reward"]["collision_dist_m"] == 0.6
    assert first["train_config"]["validate_crowd"] == "replay-val"
    # warm start: update 1 began from the committed weights (one update moves them a little)
    committed = torch.load(DEFAULT_CHECKPOINT, weights_only=True)["policy_state"]
    diff = max(float((first["policy_state"][k] - v).abs().max()) for k, v in committed.items())
    assert 0 < diff < 0.05
    val = list(csv.DictReader((out / "validation.csv").open()))
    blind = list(csv.DictReader((out / "validation_blind.csv").open()))
    assert [int(r["update"]) for r in val] == [1, 2] == [int(r["update"]) for r in blind]
    assert all(r["p_invisible"] == "1" and r["episodes"] == "4" for r in val)
    assert all(r["episodes"] == "10" for r in blind)
    kinds = list(csv.DictReader((out / "kinds.csv").open()))
    assert [r["crowd"] for r in kinds] == ["replay", "blind", "visible"] * 2
    assert [float(r["density"]) for r in kinds if r["update"] == "1"][0] == pytest.approx(0.3)
    assert main([*common, "--steps", "768", "--resume"]) == 0
    second = torch.load(out / "last.pt", weights_only=True)
    assert second["update"] == 3 and second["train_config"]["env"] == env
    d3 = [float(r["density"]) for r in csv.DictReader((out / "kinds.csv").open())
          if r["update"] == "3"]
    assert d3 and d3[0] == pytest.approx(0.3 + 0.7 * 512 / 1024)
    capsys.readouterr()
    assert main(["train", "rl", "--eval", "--checkpoint", str(out / "last.pt"), "--episodes", "4",
                 "--eval-crowd", "blind"]) == 0
    assert "[crowd blind]" in capsys.readouterr().out


def test_crowd_config_restricts_the_mix() -> None:
    from planners.rl.env import margin_mix_config

    cfg = margin_mix_config()
    val = crowd_config(cfg, "replay-val").mix
    assert val is not None and val.p_replay == 1.0 and val.replay_split == "val"
    blind = crowd_config(cfg, "blind").mix
    assert blind is not None and blind.p_replay == 0.0 and blind.p_blind == 1.0
    assert crowd_config(cfg, "mix") == cfg


@needs_data
def test_sigterm_writes_last_and_stops(tmp_path: Path) -> None:
    out = tmp_path / "rl"
    cmd = [sys.executable, "-m", "planners.rl.cli", "--envs", "4", "--out", str(out),
           "--no-progress", "--steps", "10000000", "--margin-mix", "--checkpoint-every", "1e9"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:  # wait for the first update's row
            rows = (out / "curve.csv").read_text().splitlines() if (out / "curve.csv").is_file() \
                else []
            if len(rows) >= 2:
                break
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        text, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, text
    assert "stopped by signal" in text
    ckpt = torch.load(out / "last.pt", weights_only=True)
    assert ckpt["update"] >= 1 and ckpt["env_steps"] == 256 * ckpt["update"]
