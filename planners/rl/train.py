"""Training loop of crowdattn-rl: rollouts, PPO updates, checkpoints, curve, evaluation.

``train(config, out_dir)`` writes into ``out_dir`` (default ``out/rl``):

- ``last.pt`` every ``checkpoint_every_s`` seconds and at the end (full training state, so
  ``resume=True`` continues with the same optimizer, step counter, episode counters and RNG;
  the episodes running at the checkpoint are restarted from their next seed);
- ``best.pt`` whenever the success rate over the last ``window`` training episodes is the
  best so far (with at least ``window`` episodes seen);
- ``curve.csv`` (one row per update) and ``curve.png``;
- with ``validate_every`` > 0: every that many updates, ``validate_episodes`` episodes of the
  validation stream (:data:`~planners.rl.env.VALIDATION_STREAM`, disjoint from training and
  from the held-out stream) with the mean action, one row each in ``validation.csv``,
  ``val_<update>.pt`` (that training state) and ``best_val.pt`` when the validation success
  is the best so far (fewer collisions break a tie). The held-out episodes stay unseen by
  every choice made in training.

With a crowd mix (``config.env.mix``, :mod:`planners.rl.crowds`): the curriculum's density is
set before every rollout from the environment steps so far; ``kinds.csv`` gets one row per
update and crowd kind (episodes, success, collision, time-out); ``validate_crowd =
"replay-val"`` validates on the replay validation split only (students001 / zara03, last
25 %, never trained on) and chooses ``best_val.pt`` by it, while ``validation_blind.csv``
records the same policy in dense blind ORCA crowds (a quarter as many episodes, at least 10;
never used to choose).

A SIGTERM or SIGINT during training writes ``last.pt`` after the running update and stops, so
a run can be stopped and resumed at any point.

``evaluate(policy, env_config, episodes=500)`` runs held-out episodes (seed stream
:data:`~planners.rl.env.EVAL_STREAM`, never used in training) with the mean action.
"""

from __future__ import annotations

import csv
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from planners.errors import ConfigError
from planners.rl.checkpoint import env_config_from_dict, env_config_to_dict, read_checkpoint
from planners.rl.crowds import CROWD_KINDS, CrowdMixConfig
from planners.rl.env import (
    EVAL_STREAM,
    VALIDATION_STREAM,
    EpisodeRecord,
    PolicyInput,
    TrainEnvConfig,
    VecCrowdEnv,
)
from planners.rl.policy import CrowdAttnPolicy, PolicyConfig, as_tensors
from planners.rl.ppo import Batch, PPOConfig, compute_gae, gaussian_log_prob, ppo_update
from planners.types import Outcome

VALIDATION_FIELDS = ("update", "env_steps", "wall_s", "success", "collision", "timeout",
                     "mean_return", "episodes", "p_invisible", "path_ratio")
CURVE_FIELDS = (
    "update", "env_steps", "wall_s", "episodes", "success", "collision", "timeout",
    "mean_return", "window_success", "policy_loss", "value_loss", "entropy", "clip_frac",
)
KIND_FIELDS = ("update", "env_steps", "density", "crowd", "episodes", "success", "collision",
               "timeout")
VALIDATE_CROWDS = ("default", "replay-val")
EVAL_CROWDS = ("default", "mix", "replay-val", "replay-train", "blind", "visible")


def crowd_config(env: TrainEnvConfig, crowd: str) -> TrainEnvConfig:
    """``env`` with its crowds restricted to one kind of the mix, for evaluation:
    ``default`` / ``mix`` keep it; ``replay-val`` replays the validation split only,
    ``replay-train`` the training split, ``blind`` dense ORCA blind to the robot, ``visible``
    ORCA that sees it. A config without a mix gets the default mix's crowds."""
    if crowd not in EVAL_CROWDS:
        raise ConfigError(f"unknown crowd {crowd!r}; known: {', '.join(EVAL_CROWDS)}")
    if crowd in ("default", "mix"):
        return env
    mix = env.mix if env.mix is not None else CrowdMixConfig()
    shares = {"replay-val": (1.0, 0.0, "val"), "replay-train": (1.0, 0.0, "train"),
              "blind": (0.0, 1.0, mix.replay_split), "visible": (0.0, 0.0, mix.replay_split)}
    p_replay, p_blind, split = shares[crowd]
    return replace(env, mix=replace(mix, p_replay=p_replay, p_blind=p_blind, replay_split=split))


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes
    ----------
    steps : environment steps to train for (summed over the B environments).
    seed : seed of the episodes, the initial weights and the action noise.
    n_envs : B environments stepped together.
    n_steps : steps per environment per update (a rollout of ``n_envs * n_steps`` samples).
    checkpoint_every_s : wall seconds between ``last.pt`` writes.
    validate_every : updates between validations (0: none); ``validate_episodes`` episodes each,
        crowds with ``validate_p_invisible`` of them blind to the robot (the held-out setting);
        ``validate_crowd = "replay-val"``: the replay validation split instead (needs a mix).
    window : episodes in the running success rate that picks ``best.pt``.
    ppo, env, policy : algorithm, environment and network settings.
    """

    steps: int = 2_000_000
    seed: int = 0
    n_envs: int = 32
    n_steps: int = 64
    checkpoint_every_s: float = 180.0
    window: int = 300
    validate_every: int = 0
    validate_episodes: int = 200
    validate_p_invisible: float = 0.3
    validate_crowd: str = "default"
    ppo: PPOConfig = field(default_factory=PPOConfig)
    env: TrainEnvConfig = field(default_factory=TrainEnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)

    def __post_init__(self) -> None:
        if self.steps < 1 or self.n_envs < 1 or self.n_steps < 1:
            raise ConfigError("TrainConfig.steps, n_envs and n_steps must be >= 1")
        if self.validate_every < 0 or self.validate_episodes < 1:
            raise ConfigError("TrainConfig.validate_every must be >= 0, validate_episodes >= 1")
        if not 0.0 <= self.validate_p_invisible <= 1.0:
            raise ConfigError("TrainConfig.validate_p_invisible must be in [0, 1], got "
                              f"{self.validate_p_invisible}")
        if self.validate_crowd not in VALIDATE_CROWDS:
            raise ConfigError(f"TrainConfig.validate_crowd must be one of {VALIDATE_CROWDS}, "
                              f"got {self.validate_crowd!r}")
        if self.validate_crowd == "replay-val" and self.env.mix is None:
            raise ConfigError("TrainConfig.validate_crowd replay-val needs env.mix")


def _act(policy: CrowdAttnPolicy, obs: PolicyInput, hidden: torch.Tensor,
         generator: torch.Generator | None) -> tuple[torch.Tensor, ...]:
    """(action, log_prob, value, next hidden); the mean action when ``generator`` is None."""
    robot, humans, mask = as_tensors(obs.robot, obs.humans, obs.mask)
    mean, log_std, value, nxt = policy(robot, humans, mask, hidden)
    if generator is None:
        action = mean
    else:
        noise = torch.randn(mean.shape, generator=generator)
        action = mean + noise * torch.exp(log_std)
    return action, gaussian_log_prob(action, mean, log_std), value, nxt


def evaluate(
    policy: CrowdAttnPolicy, env_config: TrainEnvConfig, *, episodes: int = 500, seed: int = 10_000,
    n_envs: int = 50, stream: int = EVAL_STREAM,
) -> dict[str, float]:
    """Success / collision / time-out rates and mean return over ``episodes`` held-out
    episodes (mean action). Robot ``i`` of ``n_envs`` runs its episodes ``0, 1, ...``
    (seeds ``[seed, stream, i, c]``) until the count is reached; the set of episodes is a
    function of the seeds only."""
    n_envs = min(n_envs, episodes)
    quota = np.full(n_envs, episodes // n_envs)
    quota[: episodes % n_envs] += 1
    env = VecCrowdEnv(env_config, n_envs, seed, stream=stream)
    obs = env.reset()
    hidden = policy.initial_state(n_envs)
    records: list[EpisodeRecord] = []
    with torch.inference_mode():
        while len(records) < episodes:
            action, _, _, hidden = _act(policy, obs, hidden, None)
            obs, _, done, finished = env.step(action.numpy())
            records += [r for r in finished if r.episode < quota[r.env_index]]
            hidden = hidden * torch.as_tensor(~done, dtype=torch.float32)[:, None]
    out = {o.value: float(np.mean([r.outcome is o for r in records]))
           for o in (Outcome.SUCCESS, Outcome.COLLISION, Outcome.TIMEOUT)}
    out["mean_return"] = float(np.mean([r.episode_return for r in records]))
    out["mean_steps"] = float(np.mean([r.steps for r in records]))
    ratios = [r.path_m / r.straight_m for r in records
              if r.outcome is Outcome.SUCCESS and r.straight_m > 0]
    out["path_ratio"] = float(np.median(ratios)) if ratios else math.nan
    out["episodes"] = float(len(records))
    return out


def with_settings(
    config: TrainConfig, *, lr: float | None = None, p_robot_invisible: float | None = None,
    predicted_weight: float | None = None, validate_every: int | None = None,
    validate_p_invisible: float | None = None, validate_episodes: int | None = None,
    ttc_weight: float | None = None, ttc_horizon_s: float | None = None,
    zone_keeps_regress: bool | None = None, near_speed_weight: float | None = None,
) -> TrainConfig:
    """``config`` with the given settings replaced (None keeps a value)."""
    if validate_every is not None:
        config = replace(config, validate_every=validate_every)
    if validate_episodes is not None:
        config = replace(config, validate_episodes=validate_episodes)
    if validate_p_invisible is not None:
        config = replace(config, validate_p_invisible=validate_p_invisible)
    if lr is not None:
        config = replace(config, ppo=replace(config.ppo, lr=lr))
    env = config.env
    if p_robot_invisible is not None:
        env = replace(env, scenario=replace(env.scenario, p_robot_invisible=p_robot_invisible))
    if predicted_weight is not None:
        env = replace(env, reward=replace(env.reward, predicted_weight=predicted_weight))
    if ttc_weight is not None:
        env = replace(env, reward=replace(env.reward, ttc_weight=ttc_weight))
    if ttc_horizon_s is not None:
        env = replace(env, reward=replace(env.reward, ttc_horizon_s=ttc_horizon_s))
    if near_speed_weight is not None:
        env = replace(env, reward=replace(env.reward, near_speed_weight=near_speed_weight))
    if zone_keeps_regress is not None:
        env = replace(env, reward=replace(env.reward, zone_keeps_regress=zone_keeps_regress))
    return replace(config, env=env)


def _train_config_dict(config: TrainConfig) -> dict[str, Any]:
    d = asdict(config)
    d["env"] = env_config_to_dict(config.env)
    return d


def train_config_from_dict(d: dict[str, Any]) -> TrainConfig:
    rest = {k: v for k, v in d.items() if k not in ("ppo", "env", "policy")}
    return TrainConfig(ppo=PPOConfig(**d["ppo"]), env=env_config_from_dict(d["env"]),
                       policy=PolicyConfig(**d["policy"]), **rest)


def _save(path: Path, policy: CrowdAttnPolicy, optimizer: torch.optim.Optimizer,
          config: TrainConfig, state: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save({
        "policy_state": policy.state_dict(), "policy_config": config.policy.as_dict(),
        "env_config": env_config_to_dict(config.env), "optimizer_state": optimizer.state_dict(),
        "train_config": _train_config_dict(config), **state,
    }, tmp)
    tmp.replace(path)


def plot_curve(csv_path: Path, png_path: Path) -> None:
    """Success / collision / time-out (per update and running) and mean return vs steps; the
    validation rows (``validation.csv`` beside ``csv_path``, if any) as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    x = np.array([float(r["env_steps"]) for r in rows]) / 1e6
    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for name, colour in (("success", "tab:green"), ("collision", "tab:red"),
                         ("timeout", "tab:orange")):
        a.plot(x, col(name), color=colour, alpha=0.3, lw=0.8)
    a.plot(x, col("window_success"), color="tab:green", lw=2, label="success (running)")
    a.plot([], [], color="tab:red", label="collision")
    a.plot([], [], color="tab:orange", label="time-out")
    val_path = csv_path.with_name("validation.csv")
    val = list(csv.DictReader(val_path.open())) if val_path.is_file() else []
    if val:
        a.plot([float(r["env_steps"]) / 1e6 for r in val], [float(r["success"]) for r in val],
               "D", color="black", ms=4, label="validation success (mean action)")
    a.set(xlabel="environment steps (millions)", ylabel="rate per update", ylim=(0, 1))
    a.legend(loc="center right")
    b.plot(x, col("mean_return"), color="tab:blue", lw=0.8)
    b.set(xlabel="environment steps (millions)", ylabel="mean episode return")
    fig.suptitle("crowdattn-rl training")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def _append_validation(path: Path, state: dict[str, Any], wall_s: float,
                       metrics: dict[str, float], last: str) -> None:
    """Append one validation row (``VALIDATION_FIELDS``) to ``path``, the header first when the
    file is new; ``last`` is its ``p_invisible`` column."""
    new = not path.is_file()
    with path.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(VALIDATION_FIELDS)
        w.writerow([state["update"], state["env_steps"], round(wall_s, 1)]
                   + [last if k == "p_invisible" else f"{metrics[k]:.4g}"
                      for k in VALIDATION_FIELDS[3:]])


def _upgrade_validation_csv(path: Path, p_invisible: float) -> None:
    """Give a ``validation.csv`` written before its last columns those columns, so rows of a
    resumed run line up: ``p_invisible`` the share of blind crowds it was validated in,
    ``path_ratio`` empty (not measured then)."""
    if not path.is_file():
        return
    rows = list(csv.reader(path.open()))
    if not rows or tuple(rows[0]) == VALIDATION_FIELDS:
        return
    fill = {VALIDATION_FIELDS[:-2]: [f"{p_invisible:g}", ""], VALIDATION_FIELDS[:-1]: [""]}
    added = fill.get(tuple(rows[0]))
    if added is None:
        raise ConfigError(f"{path}: unexpected columns {rows[0]}")
    with path.open("w", newline="") as f:
        csv.writer(f).writerows([list(VALIDATION_FIELDS)] + [r + added for r in rows[1:]])


def train(
    config: TrainConfig, out_dir: str | Path = "out/rl", resume: bool = False,
    *, progress: bool = True, threads: int = 1,
    adjust: Callable[[TrainConfig], TrainConfig] | None = None,
    init_from: str | Path | None = None,
) -> Path:
    """Train (or resume) into ``out_dir``; returns the path of ``last.pt`` (module docstring).

    On ``resume`` the stored training config is used, except ``steps`` (the new target) and
    whatever ``adjust`` changes in it (e.g. the learning rate or an environment setting for a
    second phase; the changed config is stored with the following checkpoints).
    ``init_from`` (a new run only): start from that checkpoint's weights (a fresh optimizer
    and counters; its network config is used).
    """
    torch.set_num_threads(threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    last_path, best_path, csv_path = out / "last.pt", out / "best.pt", out / "curve.csv"
    generator = torch.Generator().manual_seed(config.seed)
    state: dict[str, Any] = {"env_steps": 0, "update": 0, "wall_s": 0.0, "best": -1.0,
                             "window": [], "best_val": None}
    counters = None
    if resume:
        if not last_path.is_file():
            raise ConfigError(f"--resume: no {last_path} to resume from")
        ckpt = read_checkpoint(last_path)
        config = train_config_from_dict({**ckpt["train_config"], "steps": config.steps})
        validated_at = config.validate_p_invisible
        validated_crowd = config.validate_crowd
        if adjust is not None:
            config = adjust(config)
        torch.manual_seed(config.seed)
        policy = CrowdAttnPolicy(config.policy)
        policy.load_state_dict(ckpt["policy_state"])
        optimizer = torch.optim.Adam(policy.parameters(), lr=config.ppo.lr, eps=1e-5)
        optimizer.load_state_dict(ckpt["optimizer_state"])
        for group in optimizer.param_groups:
            group["lr"] = config.ppo.lr
        generator.set_state(ckpt["generator_state"])
        counters = np.array(ckpt["episode_counters"], np.int64)
        state.update({k: ckpt[k] for k in ("env_steps", "update", "wall_s", "best", "window")})
        state["best_val"] = ckpt.get("best_val")
        if (config.validate_p_invisible != validated_at
                or config.validate_crowd != validated_crowd):
            # validation in another crowd: its scores do not compare with the stored best
            state["best_val"] = None
        _upgrade_validation_csv(out / "validation.csv", validated_at)
        _upgrade_validation_csv(out / "validation_blind.csv", 1.0)
        if not csv_path.is_file():  # a checkpoint copied without its curve: a new curve
            with csv_path.open("w", newline="") as f:
                csv.writer(f).writerow(CURVE_FIELDS)
        for path in (csv_path, out / "kinds.csv"):  # drop rows written after the checkpoint
            if not path.is_file():
                continue
            rows = list(csv.reader(path.open()))
            kept = rows[:1] + [r for r in rows[1:] if int(r[0]) <= state["update"]]
            with path.open("w", newline="") as f:
                csv.writer(f).writerows(kept)
    else:
        if adjust is not None:
            config = adjust(config)
        torch.manual_seed(config.seed)  # initial weights
        init = None
        if init_from is not None:
            init = read_checkpoint(init_from)
            config = replace(config, policy=PolicyConfig(**init["policy_config"]))
        policy = CrowdAttnPolicy(config.policy)
        if init is not None:
            policy.load_state_dict(init["policy_state"])
        optimizer = torch.optim.Adam(policy.parameters(), lr=config.ppo.lr, eps=1e-5)
        with csv_path.open("w", newline="") as f:
            csv.writer(f).writerow(CURVE_FIELDS)
    env = VecCrowdEnv(config.env, config.n_envs, config.seed, episode_counters=counters)
    window: deque[bool] = deque(state["window"], maxlen=config.window)
    obs = env.reset()
    hidden = policy.initial_state(config.n_envs)
    t_start = time.perf_counter() - state["wall_s"]
    t_saved = time.perf_counter()
    T, B = config.n_steps, config.n_envs
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=state["env_steps"], unit="step", smoothing=0.05)

    def save(path: Path) -> None:
        _save(path, policy, optimizer, config, {
            "env_steps": state["env_steps"], "update": state["update"],
            "wall_s": time.perf_counter() - t_start, "best": state["best"],
            "window": list(window), "episode_counters": env.episode_counters.tolist(),
            "best_val": state["best_val"],
            "generator_state": generator.get_state(),
        })

    if config.validate_crowd == "replay-val":
        val_env = crowd_config(config.env, "replay-val")
        validated_p = 1.0  # replayed people never see the robot
    else:
        val_env = replace(config.env, scenario=replace(
            config.env.scenario, p_robot_invisible=config.validate_p_invisible))
        validated_p = config.validate_p_invisible
    val_path = out / "validation.csv"
    kinds_path = out / "kinds.csv"

    def validate() -> None:
        m = evaluate(policy, val_env, episodes=config.validate_episodes,
                     stream=VALIDATION_STREAM)
        if config.validate_crowd == "replay-val":
            mb = evaluate(policy, crowd_config(config.env, "blind"),  # a quarter: dense ORCA
                          episodes=max(10, config.validate_episodes // 4),  # is the slow part
                          stream=VALIDATION_STREAM)
            _append_validation(out / "validation_blind.csv", state,
                               time.perf_counter() - t_start, mb, "1")
        _append_validation(val_path, state, time.perf_counter() - t_start, m,
                           f"{validated_p:g}")
        save(out / f"val_{state['update']}.pt")  # every validated policy, to choose from later
        if bar is None:
            print(f"validation at update {state['update']}: success {m['success']:.3f} "
                  f"collision {m['collision']:.3f} time-out {m['timeout']:.3f} "
                  f"path / straight line {m['path_ratio']:.2f}", flush=True)
        score = (m["success"], -m["collision"])
        if state["best_val"] is None or score > tuple(state["best_val"]):
            state["best_val"] = list(score)
            save(out / "best_val.pt")

    stop: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        stop.append(signum)

    previous = ({sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
                if threading.current_thread() is threading.main_thread() else {})
    while state["env_steps"] < config.steps and not stop:
        if config.env.mix is not None:
            env.density = config.env.mix.density_at(state["env_steps"])
        buf: dict[str, list[Any]] = {k: [] for k in (
            "robot", "humans", "mask", "hidden", "actions", "log_prob", "values", "rewards",
            "dones")}
        finished_all = []
        with torch.no_grad():
            for _ in range(T):
                action, logp, value, nxt = _act(policy, obs, hidden, generator)
                buf["robot"].append(obs.robot)
                buf["humans"].append(obs.humans)
                buf["mask"].append(obs.mask)
                buf["hidden"].append(hidden)
                buf["actions"].append(action)
                buf["log_prob"].append(logp)
                buf["values"].append(value.numpy())
                obs, reward, done, finished = env.step(action.numpy())
                buf["rewards"].append(reward * config.ppo.reward_scale)
                buf["dones"].append(done)
                finished_all += finished
                hidden = nxt * torch.as_tensor(~done, dtype=torch.float32)[:, None]
            robot, humans, mask = as_tensors(obs.robot, obs.humans, obs.mask)
            last_value = policy(robot, humans, mask, hidden)[2].numpy()
        adv, ret = compute_gae(
            np.stack(buf["rewards"]), np.stack(buf["values"]), np.stack(buf["dones"]),
            last_value, gamma=config.ppo.gamma, lam=config.ppo.gae_lambda,
        )
        batch = Batch(
            robot=torch.as_tensor(np.concatenate(buf["robot"])),
            humans=torch.as_tensor(np.concatenate(buf["humans"])),
            mask=torch.as_tensor(np.concatenate(buf["mask"])),
            hidden=torch.cat(buf["hidden"]), actions=torch.cat(buf["actions"]),
            log_prob=torch.cat(buf["log_prob"]),
            advantages=torch.as_tensor(adv.reshape(-1), dtype=torch.float32),
            returns=torch.as_tensor(ret.reshape(-1), dtype=torch.float32),
        )
        stats = ppo_update(policy, optimizer, batch, config.ppo, generator)
        state["env_steps"] += T * B
        state["update"] += 1
        for r in finished_all:
            window.append(r.outcome is Outcome.SUCCESS)
        n_ep = len(finished_all)
        rate = {o: (np.mean([r.outcome is o for r in finished_all]) if n_ep else "")
                for o in (Outcome.SUCCESS, Outcome.COLLISION, Outcome.TIMEOUT)}
        win = float(np.mean(window)) if window else ""
        row = [state["update"], state["env_steps"], round(time.perf_counter() - t_start, 1), n_ep,
               rate[Outcome.SUCCESS], rate[Outcome.COLLISION], rate[Outcome.TIMEOUT],
               np.mean([r.episode_return for r in finished_all]) if n_ep else "", win,
               stats["policy_loss"], stats["value_loss"], stats["entropy"], stats["clip_frac"]]
        with csv_path.open("a", newline="") as f:
            csv.writer(f).writerow([f"{v:.4g}" if isinstance(v, float) else v for v in row])
        if config.env.mix is not None:
            new_k = not kinds_path.is_file()
            with kinds_path.open("a", newline="") as f:
                w = csv.writer(f)
                if new_k:
                    w.writerow(KIND_FIELDS)
                for kind in CROWD_KINDS:
                    rs = [r for r in finished_all if r.crowd == kind]
                    w.writerow([state["update"], state["env_steps"], f"{env.density:.3f}", kind,
                                len(rs)] + [f"{np.mean([r.outcome is o for r in rs]):.3f}"
                                            if rs else "" for o in (
                                                Outcome.SUCCESS, Outcome.COLLISION,
                                                Outcome.TIMEOUT)])
        if bar is not None:
            bar.update(T * B)
            bar.set_postfix(success=f"{win:.2f}" if win != "" else "-", ep=n_ep)
        if bar is None and state["update"] % 10 == 0:
            print(f"update {state['update']} steps {state['env_steps']} "
                  f"wall {(time.perf_counter() - t_start) / 60:.1f} min "
                  f"success(last {len(window)}) {win if win == '' else f'{win:.3f}'} "
                  f"density {env.density:.2f}", flush=True)
        if len(window) == config.window and win > state["best"]:
            state["best"] = win
            save(best_path)
        if config.validate_every and state["update"] % config.validate_every == 0:
            validate()
        if time.perf_counter() - t_saved >= config.checkpoint_every_s:
            save(last_path)
            plot_curve(csv_path, out / "curve.png")
            t_saved = time.perf_counter()
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    save(last_path)
    plot_curve(csv_path, out / "curve.png")
    if bar is not None:
        bar.close()
    if stop:
        print(f"stopped by signal {stop[0]} after update {state['update']}: wrote {last_path}",
              flush=True)
    return last_path
