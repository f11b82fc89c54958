"""How dense the training crowds are, and how fast the environment steps.

``python -m planners.rl.crowdstats [--steps 300] [--envs 32] [--figure docs/img/rl_crowd_gaps.png]``
runs the issue-23 training environment (:func:`~planners.rl.env.margin_mix_config`) with
robots driving straight at their goals at full speed (many collisions, so many resets: the
pessimistic case for the step rate), prints the environment's steps/s at batch
``--envs`` (the environment alone, no network), and, every 10 steps, collects every person's
centre distance to their nearest neighbour in each crowd (:func:`crowd_gaps`); it prints the
share of gaps under 1.0 m and 0.8 m and the median by crowd kind, at the curriculum's start
density and at full density, beside UNIV's (students003, every 10th frame), and draws the
distributions (``--figure``).

``python -m planners.rl.crowdstats --collisions CHECKPOINT [--crowd replay-val] [--episodes
200]`` instead runs held-out episodes (seed stream 1, mean action) of that crowd kind and
describes each collision (:func:`collision_anatomy`): the robot's speed, how fast it closed
in on the person it hit and how fast that person closed in on it, at the collision step.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.rl.crowds import nearest_neighbour_gaps
from planners.rl.env import TrainEnvConfig, VecCrowdEnv, margin_mix_config


@dataclass(frozen=True)
class GapSample:
    """Nearest-neighbour gaps (m) by crowd kind, and the env's steps per second."""

    gaps: dict[str, np.ndarray]
    steps_per_s: float

    def all(self) -> np.ndarray:
        return np.concatenate(list(self.gaps.values())) if self.gaps else np.zeros(0)


def crowd_gaps(config: TrainEnvConfig, *, n_envs: int = 32, steps: int = 300, seed: int = 0,
               density: float = 1.0, every: int = 10) -> GapSample:
    """Run ``steps`` steps of ``n_envs`` robots driving at full speed to their goals; every
    ``every`` steps each crowd's nearest-neighbour gaps (all its people), by crowd kind."""
    env = VecCrowdEnv(config, n_envs, seed)
    env.density = density
    env.reset()
    action = np.tile([1.0, 0.0], (n_envs, 1))
    gaps: dict[str, list[np.ndarray]] = {}
    stepping = 0.0
    for k in range(steps):
        t0 = time.perf_counter()
        env.step(action)
        stepping += time.perf_counter() - t0
        if k % every:
            continue
        for i, crowd in enumerate(env._crowds):
            if crowd is not None:
                gaps.setdefault(env.kind[i], []).append(nearest_neighbour_gaps(crowd.pos_m))
    return GapSample({k: np.concatenate(v) for k, v in gaps.items()},
                     steps * n_envs / max(stepping, 1e-9))


@dataclass(frozen=True)
class CollisionAnatomy:
    """Outcome counts of ``episodes`` held-out episodes and, per collision, ``robot_speed``,
    ``robot_closing`` (robot velocity towards the person hit) and ``person_closing`` (the
    person's velocity towards the robot), m/s, at the collision step."""

    outcomes: dict[str, int]
    robot_speed: np.ndarray
    robot_closing: np.ndarray
    person_closing: np.ndarray

    def summary(self) -> str:
        n = self.robot_speed.size
        text = ", ".join(f"{k} {v}" for k, v in sorted(self.outcomes.items()))
        if n == 0:
            return text
        return (f"{text}; of the {n} collisions: robot under 0.3 m/s in "
                f"{int((self.robot_speed < 0.3).sum())}, robot not closing in (the person "
                f"walked into it) in {int((self.robot_closing <= 0.05).sum())}; median robot "
                f"speed {np.median(self.robot_speed):.2f} m/s, median person closing speed "
                f"{np.median(self.person_closing):.2f} m/s")


def collision_anatomy(checkpoint: str | Path, crowd: str = "replay-val", *,
                      episodes: int = 200, n_envs: int = 50) -> CollisionAnatomy:
    """Run held-out episodes of ``checkpoint`` in ``crowd`` and describe its collisions."""
    import torch

    from planners.rl.checkpoint import load_policy
    from planners.rl.env import EVAL_STREAM
    from planners.rl.train import _act, crowd_config

    policy, cfg, _ = load_policy(checkpoint)
    cfg = crowd_config(cfg, crowd)
    n_envs = min(n_envs, episodes)
    ends: dict[int, tuple[np.ndarray, ...]] = {}

    class _Env(VecCrowdEnv):
        def _start(self, i: int) -> None:  # the ending state, before the next episode
            c = self._crowds[i]
            if c is not None and c.pos_m.shape[0]:
                j = int(np.argmin(np.hypot(*(c.pos_m - self.pos_m[i]).T)))
                ends[i] = (self.vel_mps[i].copy(), self.pos_m[i].copy(), c.pos_m[j].copy(),
                           c.vel_mps[j].copy())
            super()._start(i)

    env = _Env(cfg, n_envs, 10_000, stream=EVAL_STREAM)
    obs = env.reset()
    hidden = policy.initial_state(n_envs)
    outcomes: dict[str, int] = {}
    rows: list[tuple[float, float, float]] = []
    done_n = 0
    with torch.inference_mode():
        while done_n < episodes:
            action, _, _, hidden = _act(policy, obs, hidden, None)
            obs, _, done, finished = env.step(action.numpy())
            for r in finished:
                if done_n >= episodes:
                    break
                done_n += 1
                outcomes[r.outcome.value] = outcomes.get(r.outcome.value, 0) + 1
                if r.outcome.value == "collision":
                    v, p, q, u = ends[r.env_index]
                    e = (q - p) / max(float(np.hypot(*(q - p))), 1e-9)
                    rows.append((float(np.hypot(*v)), float(v @ e), float(-(u @ e))))
            hidden = hidden * torch.as_tensor(~done, dtype=torch.float32)[:, None]
    a = np.asarray(rows, float).reshape(-1, 3)
    return CollisionAnatomy(outcomes, a[:, 0], a[:, 1], a[:, 2])


def univ_gaps(every: int = 10) -> np.ndarray:
    """UNIV's (students003) nearest-neighbour gaps over every ``every``-th frame."""
    from planners.sim.datasets import load_scene

    traj = load_scene("univ")
    out = [nearest_neighbour_gaps(traj.at(f)[1]) for f in range(0, traj.n_frames, every)]
    return np.concatenate(out)


def share_under(gaps: np.ndarray, d_m: float) -> float:
    return float(np.mean(gaps < d_m)) if gaps.size else float("nan")


def summary(name: str, gaps: np.ndarray) -> str:
    return (f"{name:<22} n {gaps.size:>7}  < 1.0 m {share_under(gaps, 1.0):6.1%}  "
            f"< 0.8 m {share_under(gaps, 0.8):6.1%}  median {np.median(gaps):.2f} m")


def plot(curves: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    bins = [0.1 * k for k in range(41)]
    for name, g in curves.items():
        ax.hist(np.clip(g, 0, 4.0), bins=bins, density=True, histtype="step", lw=1.8,
                label=f"{name} ({share_under(g, 1.0):.0%} < 1 m)")
    ax.axvline(1.0, color="grey", ls=":", lw=1)
    ax.set(xlabel="distance to the nearest neighbour (m, centres; 4 m = 4 m or more)",
           ylabel="density", title="crowdattn-rl training crowds vs UNIV")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m planners.rl.crowdstats", description=__doc__)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--envs", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", default=None, help="PNG of the gap distributions")
    p.add_argument("--collisions", default=None, metavar="CHECKPOINT",
                   help="describe the collisions of this checkpoint instead")
    p.add_argument("--crowd", default="replay-val",
                   choices=("mix", "replay-val", "replay-train", "blind", "visible"))
    p.add_argument("--episodes", type=int, default=200)
    args = p.parse_args(argv)
    if args.collisions:
        anatomy = collision_anatomy(args.collisions, args.crowd, episodes=args.episodes)
        print(f"{args.collisions} [{args.crowd}, {args.episodes} held-out episodes]: "
              f"{anatomy.summary()}")
        return 0
    config = margin_mix_config()
    assert config.mix is not None
    full = crowd_gaps(config, n_envs=args.envs, steps=args.steps, seed=args.seed)
    start = crowd_gaps(config, n_envs=args.envs, steps=args.steps, seed=args.seed,
                       density=config.mix.density_start)
    print(f"environment alone: {full.steps_per_s:.0f} steps/s at batch {args.envs} "
          f"(full density), {start.steps_per_s:.0f} at the start density")
    univ = univ_gaps()
    print(summary("UNIV (students003)", univ))
    print(summary("training, full density", full.all()))
    for kind, g in sorted(full.gaps.items()):
        print(summary(f"  {kind}", g))
    print(summary(f"training, density {config.mix.density_start:g}", start.all()))
    if args.figure:
        curves = {"UNIV (students003)": univ, "training mix, full density": full.all(),
                  f"training mix, density {config.mix.density_start:g}": start.all()}
        curves.update({f"  {k}": g for k, g in sorted(full.gaps.items())})
        plot(curves, Path(args.figure))
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
