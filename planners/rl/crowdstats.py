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
    args = p.parse_args(argv)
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
