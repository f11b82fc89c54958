"""``python -m planners.rl.shield_tune``: tune crowdattn-rl-shield on replay validation only.

The planner runs in the loop of the RL environment (:class:`~planners.rl.env.VecCrowdEnv`) on
the replay *validation* split (the people of ``students001`` and ``zara03`` whose tracks start
in the last 25 % of the recording; :mod:`planners.rl.recordings`), on the validation seed
stream (:data:`~planners.rl.env.VALIDATION_STREAM`, seed 10,000: the episodes that choose
checkpoints), never on benchmark trials. The robot is the benchmark's: holonomic, 1.75 m/s,
collision at 0.5 m (the committed policy's setting), time limit 6 x the straight-line travel
time. Each setting (horizon T, margin, headings of the candidate grid; ``none`` is the pure
policy) runs the same episodes; the choice is the highest success, then the fewest
collisions, then the lowest intervention rate. Writes a CSV (one row per setting) and prints
the table::

    python -m planners.rl.shield_tune --episodes 150 --out out/shield_tune.csv

Per episode: outcome, ``min_dist_m`` (the smallest robot-person centre distance over the
states the planner saw, i.e. before each step), ``path_m`` (sum of commanded speed x dt, the
holonomic robot's exact path) and the shield's intervention rate (replaced commands / steps).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from planners.errors import ConfigError
from planners.rl.checkpoint import DEFAULT_CHECKPOINT, load_policy
from planners.rl.env import VALIDATION_STREAM, TrainEnvConfig, VecCrowdEnv
from planners.rl.features import goal_frame, to_frame
from planners.rl.planner import CrowdAttnPlanner
from planners.rl.train import crowd_config
from planners.shield import ShieldConfig, ShieldedPlanner, VelocityObstacleShield
from planners.types import HolonomicAction, Observation, Outcome, Planner

V_MAX_MPS = 1.75
VALIDATION_SEED = 10_000  # planners.rl.train.evaluate's default: the checkpoint-choosing episodes
TABLE_COLUMNS = ("setting", "horizon_s", "margin_m", "n_headings", "episodes", "success",
                 "collision", "timeout", "min_dist_m", "path_m", "intervention_rate", "chosen")


@dataclass(frozen=True)
class Setting:
    """One row of the tuning table: the shield's numbers, or None for the pure policy."""

    shield: ShieldConfig | None

    @property
    def label(self) -> str:
        s = self.shield
        if s is None:
            return "none"
        return f"T{s.horizon_s:g}-m{s.margin_m:g}-h{s.n_headings}"


DEFAULT_SETTINGS: tuple[Setting, ...] = (
    Setting(None),
    Setting(ShieldConfig(horizon_s=1.0, margin_m=0.1)),
    Setting(ShieldConfig(horizon_s=2.0, margin_m=0.1)),
    Setting(ShieldConfig(horizon_s=3.0, margin_m=0.1)),
    Setting(ShieldConfig(horizon_s=2.0, margin_m=0.0)),
    Setting(ShieldConfig(horizon_s=2.0, margin_m=0.2)),
    Setting(ShieldConfig(horizon_s=2.0, margin_m=0.1, n_headings=32)),
)


def parse_settings(text: str) -> tuple[Setting, ...]:
    """``none,T:margin[:headings],...`` -> settings (``2:0.1`` = T 2 s, margin 0.1 m)."""
    out: list[Setting] = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        if item == "none":
            out.append(Setting(None))
            continue
        parts = item.split(":")
        if len(parts) not in (2, 3):
            raise ConfigError(f"--settings: {item!r} is not none or T:margin[:headings]")
        try:
            kw: dict[str, float | int] = {"horizon_s": float(parts[0]), "margin_m": float(parts[1])}
            if len(parts) == 3:
                kw["n_headings"] = int(parts[2])
        except ValueError:
            raise ConfigError(f"--settings: {item!r} has a non-number") from None
        out.append(Setting(ShieldConfig(**kw)))  # type: ignore[arg-type]
    if not out:
        raise ConfigError("--settings: no setting given")
    return tuple(out)


def validation_env(env: TrainEnvConfig) -> TrainEnvConfig:
    """``env`` (the checkpoint's) replaying the validation split only, with the benchmark's
    robot (holonomic, 1.75 m/s) and time limit (6 x travel time)."""
    scenario = replace(env.scenario, v_max_mps=(V_MAX_MPS, V_MAX_MPS), p_unicycle=0.0)
    return crowd_config(replace(env, scenario=scenario, time_limit_factor=6.0), "replay-val")


def planner_factory(setting: Setting, checkpoint: Path) -> Callable[[], Planner]:
    """Builds the planner of one setting: the policy, shielded unless the setting is none
    (the composition the registry's ``crowdattn-rl-shield`` builds)."""
    def make() -> Planner:
        policy = CrowdAttnPlanner(checkpoint=checkpoint, v_max_mps=V_MAX_MPS)
        if setting.shield is None:
            return policy
        return ShieldedPlanner(name="crowdattn-rl-shield", policy=policy,
                               shield=VelocityObstacleShield(setting.shield, V_MAX_MPS))
    return make


def run_episodes(make: Callable[[], Planner], env_config: TrainEnvConfig, *, episodes: int,
                 n_envs: int = 16, seed: int = VALIDATION_SEED,
                 stream: int = VALIDATION_STREAM) -> pd.DataFrame:
    """Run one planner per robot of a :class:`VecCrowdEnv` until ``episodes`` episodes ended.

    Robot ``i`` of ``n_envs`` runs its episodes ``0, 1, ...`` (seeds ``[seed, stream, i, c]``)
    up to its quota, as :func:`planners.rl.train.evaluate` does, so every setting meets the
    same episodes. Returns one row per episode: ``env_index, episode, outcome, steps,
    min_dist_m, path_m, intervention_rate`` (NaN for a planner without a shield).
    """
    n_envs = min(n_envs, episodes)
    quota = np.full(n_envs, episodes // n_envs)
    quota[: episodes % n_envs] += 1
    env = VecCrowdEnv(env_config, n_envs, seed, stream=stream)
    env.reset()
    dt = env_config.dt_s
    planners = [make() for _ in range(n_envs)]
    for i, p in enumerate(planners):
        p.reset(scene="replay-val", goal_m=env.goal_m[i].copy(), dt_s=dt)
    min_dist = np.full(n_envs, np.inf)
    path = np.zeros(n_envs)
    interventions = np.zeros(n_envs)
    rows: list[dict[str, object]] = []
    while len(rows) < episodes:
        pos, vel, present = env.people()
        world = np.zeros((n_envs, 2))
        for i, p in enumerate(planners):
            ped_pos, ped_vel = pos[i][present[i]], vel[i][present[i]]
            if ped_pos.shape[0]:
                min_dist[i] = min(min_dist[i], float(np.hypot(*(ped_pos - env.pos_m[i]).T).min()))
            obs = Observation(
                t_s=float(env.steps[i]) * dt, dt_s=dt, robot_pos_m=env.pos_m[i].copy(),
                robot_vel_mps=env.vel_mps[i].copy(), robot_heading_rad=float(env.heading_rad[i]),
                goal_m=env.goal_m[i].copy(), ped_ids=np.arange(ped_pos.shape[0]),
                ped_pos_m=ped_pos, ped_vel_mps=ped_vel)
            plan = p.act(obs)
            a = plan.action
            assert isinstance(a, HolonomicAction)
            world[i] = (a.vx_mps, a.vy_mps)
            if isinstance(p, ShieldedPlanner):
                interventions[i] = p.interventions_
        path += np.hypot(world[:, 0], world[:, 1]) * dt
        actions = to_frame(world, goal_frame(env.pos_m, env.goal_m)) / env.v_max_mps[:, None]
        _, _, done, finished = env.step(actions)
        for r in finished:
            i = r.env_index
            if r.episode < quota[i]:
                rows.append({
                    "env_index": i, "episode": r.episode, "outcome": r.outcome.value,
                    "steps": r.steps, "min_dist_m": min_dist[i], "path_m": path[i],
                    "intervention_rate": (interventions[i] / r.steps
                                          if isinstance(planners[i], ShieldedPlanner)
                                          else math.nan),
                })
        for i in map(int, np.flatnonzero(done)):
            planners[i].reset(scene="replay-val", goal_m=env.goal_m[i].copy(), dt_s=dt)
            min_dist[i], path[i], interventions[i] = np.inf, 0.0, 0.0
    return pd.DataFrame(rows).sort_values(["env_index", "episode"]).reset_index(drop=True)


def summarise(setting: Setting, episodes: pd.DataFrame) -> dict[str, object]:
    """One table row: rates over the episodes, means of min distance, path, intervention
    rate."""
    s = setting.shield
    out = episodes.outcome
    return {
        "setting": setting.label,
        "horizon_s": s.horizon_s if s else math.nan,
        "margin_m": s.margin_m if s else math.nan,
        "n_headings": s.n_headings if s else 0,
        "episodes": len(episodes),
        "success": float((out == Outcome.SUCCESS.value).mean()),
        "collision": float((out == Outcome.COLLISION.value).mean()),
        "timeout": float((out == Outcome.TIMEOUT.value).mean()),
        "min_dist_m": float(episodes.min_dist_m.replace(np.inf, np.nan).mean()),
        "path_m": float(episodes.path_m.mean()),
        "intervention_rate": float(episodes.intervention_rate.mean()),
    }


def choose(table: pd.DataFrame) -> int:
    """Index of the chosen shield setting: highest success, then fewest collisions, then the
    lowest intervention rate (the pure policy is a reference, never chosen)."""
    shields = table[table.setting != "none"]
    if shields.empty:
        raise ConfigError("no shield setting to choose from")
    ranked = shields.sort_values(["success", "collision", "intervention_rate"],
                                 ascending=[False, True, True], kind="stable")
    return int(ranked.index[0])


def tune(settings: Sequence[Setting], *, episodes: int, checkpoint: Path = DEFAULT_CHECKPOINT,
         n_envs: int = 16, log: Callable[[str], None] | None = None) -> pd.DataFrame:
    """The tuning table (:data:`TABLE_COLUMNS`), one row per setting, ``chosen`` marked."""
    _, env_config, _ = load_policy(checkpoint)
    env = validation_env(env_config)
    rows = []
    for s in settings:
        eps = run_episodes(planner_factory(s, checkpoint), env, episodes=episodes, n_envs=n_envs)
        rows.append(summarise(s, eps))
        if log is not None:
            r = rows[-1]
            log(f"{s.label}: success {r['success']:.3f} collision {r['collision']:.3f} "
                f"timeout {r['timeout']:.3f}")
    table = pd.DataFrame(rows)
    table["chosen"] = False
    if (table.setting != "none").any():
        table.loc[choose(table), "chosen"] = True
    return table[list(TABLE_COLUMNS)]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m planners.rl.shield_tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=150, help="episodes per setting (150)")
    ap.add_argument("--settings", default=None,
                    help="none,T:margin[:headings],... (default: the pure policy and 6 shields)")
    ap.add_argument("--out", type=Path, default=Path("out/shield_tune.csv"))
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--n-envs", type=int, default=16)
    args = ap.parse_args(argv)
    try:
        settings = parse_settings(args.settings) if args.settings else DEFAULT_SETTINGS
        if args.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
        table = tune(settings, episodes=args.episodes, checkpoint=args.checkpoint,
                     n_envs=args.n_envs, log=lambda m: print(m, file=sys.stderr, flush=True))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False)
    print(table.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
