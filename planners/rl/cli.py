"""``crowdnav train rl``: train, resume, evaluate and export the crowdattn-rl policy.

- ``crowdnav train rl --steps N --seed S [--resume] [--out DIR]`` trains into ``DIR``
  (default ``out/rl``; ``last.pt``, ``best.pt``, ``curve.csv``, ``curve.png``).
- ``crowdnav train rl --eval [--checkpoint PATH] [--episodes 500]`` runs held-out episodes
  (seeds disjoint from training) and prints success / collision / time-out.
- ``crowdnav train rl --export [--checkpoint PATH]`` evaluates the checkpoint (default
  ``DIR/best.pt``) on the held-out episodes and writes the slim, committed copy
  ``planners/checkpoints/crowdattn_rl.pt`` with its record ``crowdattn_rl.md`` and curve PNG
  (``--export-to FILE``: elsewhere, e.g. the field drive's ``crowdattn_rl_field.pt``).
- ``--field`` (a new run; with ``--init-from`` from that checkpoint's environment): the field
  robot's environment (:func:`planners.rl.env.field_drive_config`), people through the camera
  tracker (``--camera-*`` change :data:`planners.camera.FIELD_CAMERA`).
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from planners.errors import ConfigError

HELP = "crowdattn-rl policy: PPO in ORCA training crowds (train, --eval, --export)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=2_000_000, help="environment steps in total "
                   "(on --resume: the new total)")
    p.add_argument("--seed", type=int, default=0, help="seed of episodes, weights, noise")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--out", default="out/rl", help="output folder (default out/rl)")
    p.add_argument("--envs", type=int, default=None, help="environments stepped together (32)")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (3e-4)")
    p.add_argument("--p-invisible", type=float, default=None,
                   help="share of episodes whose people do not see the robot (0.3); with "
                   "--resume it replaces the stored value, with --eval it sets the test crowd")
    p.add_argument("--predicted-weight", type=float, default=None,
                   help="weight of the predicted-collision penalty (0.1); with --resume it "
                   "replaces the stored value")
    p.add_argument("--ttc-weight", type=float, default=None,
                   help="weight of the time-to-collision penalty (0: off); with --resume it "
                   "replaces the stored value (docs/rl.md)")
    p.add_argument("--ttc-horizon-s", type=float, default=None,
                   help="horizon of the time-to-collision penalty, s (0: off); with --resume it "
                   "replaces the stored value")
    p.add_argument("--near-speed-weight", type=float, default=None,
                   help="weight of the speed-near-people penalty, per m/s (0: off); with "
                   "--resume it replaces the stored value (reward.py)")
    p.add_argument("--zone-regress", action="store_true", default=None,
                   help="in the discomfort zone that replaces progress, a step away from the "
                   "goal still costs its progress (RewardConfig.zone_keeps_regress); with "
                   "--resume it turns it on for the stored run")
    p.add_argument("--validate-every", type=int, default=None,
                   help="updates between validations on their own seed stream (0: none); "
                   "OUT/validation.csv and OUT/best_val.pt; with --resume it replaces the "
                   "stored value")
    p.add_argument("--validate-episodes", type=int, default=None,
                   help="episodes per validation (200); with --resume it replaces the stored "
                   "value")
    p.add_argument("--validate-p-invisible", type=float, default=None,
                   help="share of the validation crowds blind to the robot (0.3, the held-out "
                   "setting); with --resume it replaces the stored value and restarts "
                   "best_val.pt's choice")
    p.add_argument("--margin-mix", action="store_true",
                   help="a new run in the issue-23 environment: crowd mix (replay / dense blind "
                   "ORCA / ORCA that sees the robot) with a density curriculum, training "
                   "collision 0.6 m, discomfort zone to 0.95 m replacing progress, 6x time "
                   "limit; validation on the replay validation split (docs/rl.md)")
    p.add_argument("--curriculum-steps", type=int, default=None,
                   help="with --margin-mix: steps over which the crowd density rises to full "
                   "(4000000)")
    p.add_argument("--field", action="store_true",
                   help="a new run (with --init-from: from that checkpoint's environment) for "
                   "the field robot: differential drive 0.8 m/s, 45 deg/s, people seen through "
                   "the camera tracker (planners.camera.FIELD_CAMERA; the --camera-* flags "
                   "change it)")
    p.add_argument("--camera-fov-deg", type=float, default=None,
                   help="with --field: the camera's field of view (90)")
    p.add_argument("--camera-noise-m", type=float, default=None,
                   help="with --field: position noise, standard deviation per axis (0.05)")
    p.add_argument("--camera-dropout", type=float, default=None,
                   help="with --field: chance to miss a person in view in one frame (0.1)")
    p.add_argument("--camera-id-switch", type=float, default=None,
                   help="with --field: chance per frame that a track restarts (0.02)")
    p.add_argument("--init-from", default=None,
                   help="a new run starting from this checkpoint's weights (fresh optimizer "
                   "and counters)")
    p.add_argument("--eval-crowd", default="default",
                   choices=("default", "mix", "replay-val", "replay-train", "blind", "visible"),
                   help="crowds of --eval: default (the checkpoint's own), mix, replay-val, "
                   "replay-train, blind, visible")
    p.add_argument("--checkpoint-every", type=float, default=180.0,
                   help="seconds between OUT/last.pt writes (180)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--eval", action="store_true", help="only evaluate --checkpoint")
    p.add_argument("--export", action="store_true",
                   help="evaluate and copy the checkpoint to planners/checkpoints/")
    p.add_argument("--export-to", default=None,
                   help="with --export: the file to write (default planners/checkpoints/"
                   "crowdattn_rl.pt; the field drive's: crowdattn_rl_field.pt)")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint for --eval / --export (default OUT/best.pt)")
    p.add_argument("--episodes", type=int, default=500, help="held-out episodes (500)")


def _format(m: dict[str, float]) -> str:
    return (f"success {m['success']:.3f}  collision {m['collision']:.3f}  "
            f"time-out {m['timeout']:.3f}  mean return {m['mean_return']:.2f}  "
            f"mean steps {m['mean_steps']:.0f}  path / straight line {m['path_ratio']:.2f} "
            f"(median, successes)  ({m['episodes']:.0f} held-out episodes)")


def run(args: argparse.Namespace) -> int:
    import torch

    from planners.camera import FIELD_CAMERA
    from planners.rl.checkpoint import load_policy
    from planners.rl.env import field_drive_config, margin_mix_config
    from planners.rl.train import TrainConfig, crowd_config, evaluate, train, with_settings

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    if args.eval or args.export:
        path = Path(args.checkpoint) if args.checkpoint else out / "best.pt"
        policy, env_config, ckpt = load_policy(path)
        if args.p_invisible is not None:
            env_config = replace(env_config, scenario=replace(
                env_config.scenario, p_robot_invisible=args.p_invisible))
        env_config = crowd_config(env_config, args.eval_crowd)
        metrics = evaluate(policy, env_config, episodes=args.episodes)
        print(f"{path}: {_format(metrics)}"
              + ("" if args.eval_crowd == "default" else f"  [crowd {args.eval_crowd}]"))
        if args.export:
            _export(path, ckpt, metrics, out,
                    p_invisible=env_config.scenario.p_robot_invisible,
                    dest=None if args.export_to is None else Path(args.export_to))
        return 0
    overrides = {k: v for k, v in (("n_envs", args.envs),) if v is not None}
    config = TrainConfig(steps=args.steps, seed=args.seed,
                         checkpoint_every_s=args.checkpoint_every, **overrides)
    if args.margin_mix and not args.resume:
        env = margin_mix_config()
        assert env.mix is not None
        if args.curriculum_steps is not None:
            env = replace(env, mix=replace(env.mix, curriculum_steps=args.curriculum_steps))
        config = replace(config, env=env, validate_crowd="replay-val")
    elif args.margin_mix or args.curriculum_steps is not None:
        raise ConfigError("--margin-mix / --curriculum-steps set up a new run; --resume keeps "
                          "the stored environment")
    camera_flags = {"fov_deg": args.camera_fov_deg, "noise_m": args.camera_noise_m,
                    "p_dropout": args.camera_dropout, "p_id_switch": args.camera_id_switch}
    if args.field and not args.resume:
        base = (load_policy(args.init_from)[1] if args.init_from is not None
                else config.env)
        camera = replace(FIELD_CAMERA, **{k: v for k, v in camera_flags.items()
                                          if v is not None})
        config = replace(config, env=field_drive_config(base, camera))
    elif args.field or any(v is not None for v in camera_flags.values()):
        raise ConfigError("--field / --camera-* set up a new run; --resume keeps the stored "
                          "environment")
    if args.init_from is not None and args.resume:
        raise ConfigError("--init-from starts a new run; it does not go with --resume")
    if args.steps < 1:
        raise ConfigError("--steps must be >= 1")

    def adjust(c: TrainConfig) -> TrainConfig:
        return with_settings(c, lr=args.lr, p_robot_invisible=args.p_invisible,
                             predicted_weight=args.predicted_weight,
                             validate_every=args.validate_every,
                             validate_episodes=args.validate_episodes,
                             validate_p_invisible=args.validate_p_invisible,
                             ttc_weight=args.ttc_weight, ttc_horizon_s=args.ttc_horizon_s,
                             zone_keeps_regress=args.zone_regress,
                             near_speed_weight=args.near_speed_weight)

    last = train(config, out, resume=args.resume, progress=not args.no_progress,
                 threads=args.threads, adjust=adjust, init_from=args.init_from)
    print(f"wrote {last} (best: {out / 'best.pt'}, curve: {out / 'curve.png'})")
    return 0


def _export(path: Path, ckpt: dict[str, Any], metrics: dict[str, float], out: Path, *,
            p_invisible: float, dest: Path | None = None) -> None:
    """Slim copy + record + curve into ``dest`` (default ``planners/checkpoints/
    crowdattn_rl.pt``; module docstring)."""
    import torch

    from planners.rl.checkpoint import DEFAULT_CHECKPOINT, slim

    dest = DEFAULT_CHECKPOINT if dest is None else dest

    tc = ckpt.get("train_config", {})
    record = {
        "source": str(path), "env_steps": ckpt.get("env_steps"), "update": ckpt.get("update"),
        "wall_s": ckpt.get("wall_s"), "seed": tc.get("seed"), "heldout": metrics,
        "heldout_p_invisible": p_invisible,
        "exported": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    torch.save(slim(ckpt, record), dest)
    png = out / "curve.png"
    curve_dest = dest.with_name(dest.stem + "_curve.png")
    if png.is_file():
        shutil.copyfile(png, curve_dest)
    md = dest.with_suffix(".md")
    rest = sys.argv[sys.argv.index("rl") + 1:] if "rl" in sys.argv[1:] else sys.argv[1:]
    argv = "crowdnav train rl " + " ".join(shlex.quote(a) for a in rest)
    train_cmd = f"crowdnav train rl --steps {tc.get('steps')} --seed {tc.get('seed')}"
    if tc.get("n_envs") != 32:
        train_cmd += f" --envs {tc.get('n_envs')}"
    if tc.get("ppo", {}).get("lr") != 3e-4:
        train_cmd += f" --lr {tc['ppo']['lr']}"
    md.write_text(
        f"# {dest.name}\n\nWritten by `{argv}` on {record['exported']}.\n\n"
        f"- training command: `{train_cmd}` (then `--resume` with a larger `--steps`; the "
        "stored config is reused)\n"
        f"- source checkpoint: `{path}` (training seed {record['seed']}, "
        f"{record['env_steps']} environment steps, {record['update']} PPO updates, "
        f"wall time {float(record['wall_s'] or 0) / 60:.1f} min on the 2-core CPU machine, "
        "1 torch thread)\n"
        f"- training config: `{tc}`\n"
        f"- held-out evaluation ({metrics['episodes']:.0f} episodes, seed stream 1, "
        f"{p_invisible:.0%} of crowds blind to the robot, mean "
        f"action): success {metrics['success']:.3f}, collision {metrics['collision']:.3f}, "
        f"time-out {metrics['timeout']:.3f}, mean return {metrics['mean_return']:.2f}\n"
        f"- curve: `{curve_dest.name}`\n- size: {dest.stat().st_size / 1e6:.2f} MB\n"
    )
    print(f"wrote {dest}, {md}, {curve_dest}")


def main(argv: list[str] | None = None) -> int:
    """``python -m planners.rl.cli ...``: the same options without the ``crowdnav`` wrapper."""
    parser = argparse.ArgumentParser(prog="crowdnav train rl", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
