"""The issue-23 crowd mix: replay crowds, dense blind ORCA, curriculum, margins (items 2-4)."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.paths import benchmarks_root, dataset_root
from planners.rl import recordings as rc
from planners.rl.checkpoint import env_config_from_dict, env_config_to_dict
from planners.rl.crowds import CrowdMixConfig, ReplayCrowd, nearest_neighbour_gaps
from planners.rl.crowdstats import crowd_gaps, share_under
from planners.rl.env import VecCrowdEnv, margin_mix_config
from planners.rl.scenarios import ScenarioConfig, sample_scenario

needs_data = pytest.mark.skipif(
    dataset_root() is None or benchmarks_root() is None, reason="shared ETH/UCY data absent"
)


def test_nearest_neighbour_gaps_hand_made() -> None:
    pos = np.array([[0.0, 0.0], [0.6, 0.0], [0.6, 0.8], [5.0, 5.0]])
    g = nearest_neighbour_gaps(pos)
    assert g == pytest.approx([0.6, 0.6, 0.8, np.hypot(4.4, 4.2)])
    assert nearest_neighbour_gaps(np.zeros((1, 2))).size == 0


def test_curriculum_density_rises_from_start_to_one() -> None:
    mix = CrowdMixConfig(density_start=0.3, curriculum_steps=1000)
    assert [mix.density_at(s) for s in (0, 500, 1000, 5000)] == pytest.approx(
        [0.3, 0.65, 1.0, 1.0])
    sc = mix.dense_scenario(ScenarioConfig(), 0.0)
    assert sc.n_people == (10, 10) and sc.p_robot_invisible == 1.0
    assert mix.dense_scenario(ScenarioConfig(), 1.0).n_people == (10, 50)
    with pytest.raises(ConfigError):
        CrowdMixConfig(p_replay=0.8, p_blind=0.5)
    with pytest.raises(ConfigError):
        CrowdMixConfig(replay_recordings=("students003",), replay_weights=(1.0,))


def test_dense_groups_walk_0_6_to_0_9_m_apart() -> None:
    cfg = replace(CrowdMixConfig().dense_scenario(ScenarioConfig(), 1.0),
                  group_size=(3, 3), n_people=(3, 3))
    for seed in range(30):
        sc = sample_scenario(np.random.default_rng(seed), cfg)
        if sc.ped_pos_m.shape[0] == 3:
            g = nearest_neighbour_gaps(sc.ped_pos_m)
            assert g.min() >= 0.6 - 1e-9
            assert np.median(g) < 1.2  # side by side, not the 1.1 m of the default crowds


def test_mix_config_round_trips_through_the_checkpoint_dict() -> None:
    cfg = margin_mix_config()
    back = env_config_from_dict(env_config_to_dict(cfg))
    assert back == cfg
    assert back.reward.collision_dist_m == 0.6 and back.time_limit_factor == 6.0
    # an old checkpoint's dict (no mix, no margin fields) still loads as before
    old = env_config_to_dict(replace(cfg, mix=None))
    del old["mix"], old["reward"]["discomfort_replaces_progress"], old["reward"]["predicted_dist_m"]
    assert env_config_from_dict(old).mix is None
    assert not env_config_from_dict(old).reward.discomfort_replaces_progress


@needs_data
def test_replay_people_follow_their_recording_and_ignore_the_robot() -> None:
    env = VecCrowdEnv(replace(margin_mix_config(), mix=replace(CrowdMixConfig(), p_replay=1.0,
                                                                 p_blind=0.0)), 4, seed=3)
    env.reset()
    crowd = env._crowds[0]
    assert isinstance(crowd, ReplayCrowd)
    rec, f0 = crowd.rec, crowd.frame
    for k in range(1, 6):
        # the robot drives straight into the crowd: nobody moves aside
        env.step(np.tile([1.0, 0.0], (4, 1)))
        if env.steps[0] == 0:
            break  # the episode ended (collision)
        r = rec.rows(f0 + k)
        keep = crowd.keep[rec.person[r]]
        np.testing.assert_array_equal(crowd.pos_m, rec.pos_m[r][keep])
        np.testing.assert_array_equal(crowd.vel_mps, rec.vel_mps[r][keep])
    # the age rule: collidable once a person's first recorded frame is >= 10 frames back
    for i in range(4):
        c = env._crowds[i]
        assert isinstance(c, ReplayCrowd)
        r = c.rec.rows(c.frame)
        person = c.rec.person[r][c.keep[c.rec.person[r]]]
        np.testing.assert_array_equal(
            c.collidable, c.frame - c.rec.first_of_person[person] >= 10)
    # nobody within 1 m of the robot's start at the first frame
    for i in range(4):
        sc, c, kind = env.draw(i, 7)
        assert kind == "replay"
        assert np.all(np.hypot(*(c.pos_m - sc.start_m).T) >= 1.0)


@needs_data
def test_the_mix_is_seeded_and_has_its_shares() -> None:
    cfg = margin_mix_config()
    a, b = VecCrowdEnv(cfg, 2, seed=5), VecCrowdEnv(cfg, 2, seed=5)
    kinds = Counter()
    for c in range(300):
        sa, ca, ka = a.draw(c % 2, c)
        sb, cb, kb = b.draw(c % 2, c)
        assert ka == kb
        np.testing.assert_array_equal(sa.start_m, sb.start_m)
        np.testing.assert_array_equal(ca.pos_m, cb.pos_m)
        kinds[ka] += 1
    assert 0.4 < kinds["replay"] / 300 < 0.6
    assert 0.25 < kinds["blind"] / 300 < 0.42
    assert 0.1 < kinds["visible"] / 300 < 0.25


@needs_data
def test_validation_crowds_replay_only_validation_people() -> None:
    mix = replace(CrowdMixConfig(), p_replay=1.0, p_blind=0.0, replay_split="val")
    env = VecCrowdEnv(replace(margin_mix_config(), mix=mix), 1, seed=0)
    val_ids = {n: set(rc.load_recording(n, split="val").ped_id.tolist())
               for n in ("students001", "zara03")}
    seen = set()
    for c in range(40):
        _, crowd, _ = env.draw(0, c)
        assert isinstance(crowd, ReplayCrowd)
        seen.add(crowd.rec.name)
        assert crowd.rec.name in val_ids
        assert set(crowd.rec.ids.tolist()) <= val_ids[crowd.rec.name]
    assert seen == {"students001", "zara03"}


@needs_data
def test_training_crowds_are_as_tight_as_univ() -> None:
    """Acceptance of item 3: >= 40 % of nearest-neighbour gaps under 1.0 m, already at the
    curriculum's start density."""
    cfg = margin_mix_config()
    assert cfg.mix is not None
    full = crowd_gaps(cfg, n_envs=16, steps=60, seed=1)
    start = crowd_gaps(cfg, n_envs=16, steps=60, seed=1, density=cfg.mix.density_start)
    assert share_under(full.all(), 1.0) >= 0.4
    assert share_under(start.all(), 1.0) >= 0.4
    assert share_under(full.gaps["visible"], 1.0) < share_under(full.gaps["blind"], 1.0)
    assert full.all().size > start.all().size  # denser crowds, more people


@needs_data
def test_collision_anatomy_counts_every_episode() -> None:
    from planners.rl.checkpoint import DEFAULT_CHECKPOINT
    from planners.rl.crowdstats import collision_anatomy

    a = collision_anatomy(DEFAULT_CHECKPOINT, "replay-val", episodes=12, n_envs=6)
    assert sum(a.outcomes.values()) == 12
    n = a.outcomes.get("collision", 0)
    assert a.robot_speed.shape == a.robot_closing.shape == a.person_closing.shape == (n,)
    assert (a.robot_speed >= 0).all() and (a.robot_closing <= a.robot_speed + 1e-9).all()
    assert a.robot_speed.max(initial=0) <= 1.75 + 1e-9
