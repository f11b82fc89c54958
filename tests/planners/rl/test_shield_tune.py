"""The shield's tuning command: replay validation only, the same episodes for every setting,
the choice rule."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from planners.errors import ConfigError
from planners.rl.checkpoint import DEFAULT_CHECKPOINT, load_policy
from planners.rl.env import VALIDATION_STREAM, VecCrowdEnv
from planners.rl.recordings import RECORDINGS
from planners.rl.shield_tune import (
    Setting,
    choose,
    main,
    parse_settings,
    planner_factory,
    run_episodes,
    validation_env,
)
from planners.shield import ShieldConfig


@pytest.fixture(scope="module")
def val_env():
    _, env_config, _ = load_policy(DEFAULT_CHECKPOINT)
    return validation_env(env_config)


def test_validation_env_replays_the_validation_split_with_the_benchmark_robot(val_env):
    mix = val_env.mix
    assert mix is not None and mix.replay_split == "val" and mix.p_replay == 1.0
    assert val_env.scenario.v_max_mps == (1.75, 1.75) and val_env.scenario.p_unicycle == 0.0
    assert val_env.time_limit_factor == 6.0
    # the only recordings with validation people: students001 and zara03, other recordings
    # than the benchmark's (no source scene), never trained on
    with_val = {n for n in mix.replay_recordings if RECORDINGS[n].has_validation}
    assert with_val == {"students001", "zara03"}
    assert all(RECORDINGS[n].source_scene is None for n in with_val)
    env = VecCrowdEnv(val_env, 3, 10_000, stream=VALIDATION_STREAM)
    env.reset()
    assert env.kind == ["replay"] * 3 and not env.unicycle.any()
    assert (env.v_max_mps == 1.75).all()


def test_parse_settings():
    got = parse_settings("none, 2:0.1, 1.5:0:32")
    assert got[0] == Setting(None)
    assert got[1] == Setting(ShieldConfig(horizon_s=2.0, margin_m=0.1))
    assert got[2].shield == ShieldConfig(horizon_s=1.5, margin_m=0.0, n_headings=32)
    assert got[2].label == "T1.5-m0-h32"
    for bad in ("2", "a:b", ""):
        with pytest.raises(ConfigError, match="--settings"):
            parse_settings(bad)


def test_choose_by_success_then_collisions_then_interventions():
    table = pd.DataFrame({
        "setting": ["none", "a", "b", "c", "d"],
        "success": [0.99, 0.95, 0.97, 0.97, 0.97],
        "collision": [0.01, 0.0, 0.02, 0.01, 0.01],
        "intervention_rate": [math.nan, 0.1, 0.1, 0.3, 0.2],
    })
    assert table.setting[choose(table)] == "d"  # 'none' (the pure policy) is never chosen
    with pytest.raises(ConfigError):
        choose(table[table.setting == "none"])


def test_every_setting_meets_the_same_episodes(val_env):
    pure = run_episodes(planner_factory(Setting(None), DEFAULT_CHECKPOINT), val_env,
                        episodes=4, n_envs=2)
    shielded = run_episodes(planner_factory(Setting(ShieldConfig()), DEFAULT_CHECKPOINT),
                            val_env, episodes=4, n_envs=2)
    assert pure[["env_index", "episode"]].equals(shielded[["env_index", "episode"]])
    assert pure.intervention_rate.isna().all()
    assert shielded.intervention_rate.between(0, 1).all()
    assert set(shielded.outcome) <= {"success", "collision", "timeout"}
    assert (shielded.path_m > 0).all() and (shielded.min_dist_m > 0).all()
    again = run_episodes(planner_factory(Setting(None), DEFAULT_CHECKPOINT), val_env,
                         episodes=4, n_envs=2)
    pd.testing.assert_frame_equal(pure, again)  # deterministic


def test_command_writes_the_table(tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert main(["--episodes", "2", "--n-envs", "2", "--settings", "none,2:0.1",
                 "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert table.setting.tolist() == ["none", "T2-m0.1-h16"]
    assert table.chosen.tolist() == [False, True]
    assert "T2-m0.1-h16" in capsys.readouterr().out
    assert main(["--episodes", "0", "--out", str(out)]) == 2
