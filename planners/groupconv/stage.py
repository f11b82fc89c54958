"""group-conv as planner stages: group hulls forecast by the 3D-conv model from their images.

The pipeline (:class:`planners.pipeline.PipelinePlanner`) runs per step: representation
``build`` -> prediction ``predict`` -> layout ``at_steps``. group-conv needs both what the
representation knows (the groups, the egg model of the perception) and what the prediction
stage is fed (each entity's tracked past), so the two stages here work as a pair:

* :class:`MemberPasts` (predictor ``member-pasts``): keeps 8 steps of history per entity (the
  pipeline's :class:`~planners.history.TrackHistory`: pedestrians by id, scan points by
  nearest-neighbour matching) and returns the tracked entities' (T, 8, 2) pasts at the
  planner's 0.1 s step, unknown leading rows padded by back-extrapolating the first known
  velocity (:func:`planners.sgan.predictor.fill_leading`).
* :class:`ConvHulls` (representation ``hull-conv``): the ``hull`` representation's groups and
  hulls now; its layout's ``at_steps(pasts)`` rebuilds every group's hull at each of the 8
  past steps (eggs with finite-difference velocities, as in training), runs
  :class:`~planners.groupconv.predictor.GroupConvPredictor` once for all groups (the
  held-out model of the trial's scene, loaded once per process, warmed by the pipeline's
  warm-up steps at the first reset, torch on one thread), and returns the predicted polygons,
  which the MPC scores with the same signed distance as the other group planners.

Scan points (LiDAR) have no pasts of their own: the nearest-neighbour tracks jump between the
points the beams happen to hit, several points now share one track, and finite differences of
them are noise of 1-3 m/s. Past spaces built from such tracks were smaller than the space now
and the newest one swollen by the noisy speed (on ZARA2 trial 491: past hulls 1.3 m^2, the
newest 11.7 m^2), so the model forecast spaces 5-10x larger than now and the robot waited or
wandered (200 of 732 offline trials timed out). For scan points the layout therefore
back-extrapolates every point's past from its position now and its group's mean flow velocity
(the hull layout's ``tracked_vel``; :func:`flow_pasts`), the eggs of all past steps with that
velocity: the model sees the group's space now moving rigidly as the scan's flow says, and
forecasts its shape from there. The tracked pasts the member-pasts stage hands over are then
not used (the track history still runs: one prediction stage serves both perceptions).

A group whose space now would leave the model's 6.4 m image within the horizon
(:func:`planners.groupconv.data.fits_grid`), or a step at which the model drew nothing, falls
back to ``group-linear``'s shift of the hull now by the group's mean velocity (counted in
``ConvHullRepresentation.fallback_``). The step-time breakdown books the model under
``representation`` (where it runs) and the history under ``prediction``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from planners.errors import ConfigError
from planners.layouts import EggSpec, HullLayout, HullRepresentation
from planners.perception import Entities
from planners.predictors import extrapolate, group_mean_velocity, shift_shapes
from planners.stages import PredictionStage, RepresentationStage, StageContext

from .data import HISTORY, fits_grid, history_velocities
from .hulls import group_support_hulls

if TYPE_CHECKING:  # torch is imported only when a group-conv planner is built
    from .predictor import GroupConvPredictor

__all__ = ["ConvHullLayout", "ConvHullRepresentation", "ConvHulls", "MemberPasts",
           "MemberPastsStage", "flow_pasts"]


MAX_MEMBERS = 32
"""Members above which a group's past hulls are built from its outline only."""
_DIRECTIONS = np.stack([np.cos(np.arange(64) * np.pi / 32), np.sin(np.arange(64) * np.pi / 32)])


def _pad_to(polys: np.ndarray, n_vertices: int) -> np.ndarray:
    extra = n_vertices - polys.shape[-2]
    if extra <= 0:
        return polys
    return np.concatenate([polys, np.repeat(polys[..., -1:, :], extra, axis=-2)], axis=-2)


def flow_pasts(pos_m: np.ndarray, vel_mps: np.ndarray, steps: int, dt_s: float) -> np.ndarray:
    """(n, 2) positions now (m) and (n, 2) velocities (m/s) -> (n, steps, 2) constant-velocity
    pasts, oldest first, ``dt_s`` apart, the last row being the position now."""
    pos = np.asarray(pos_m, dtype=float)
    back = extrapolate(pos, -np.asarray(vel_mps, dtype=float), dt_s=dt_s, horizon=steps - 1)
    return np.concatenate([back[:, ::-1], pos[:, None]], axis=1)


@dataclass(frozen=True, eq=False)
class ConvHullLayout:
    """``hull-conv``: the hull layout now, and the model's polygons for the future steps."""

    hull: HullLayout
    egg: EggSpec
    predictor: GroupConvPredictor
    dt_s: float
    group_vel_mps: np.ndarray  # (G, 2) mean velocity of each group
    from_flow: bool = False
    """scan points: pasts and past eggs from the group's mean flow velocity now (see the module
    docstring)"""
    fallback_: np.ndarray = field(default_factory=lambda: np.zeros(2, np.int64))
    """[group-steps shifted linearly, all group-steps], counted over the representation's trial"""

    @property
    def tracked(self) -> np.ndarray:
        return self.hull.tracked

    @property
    def tracked_vel(self) -> np.ndarray:
        return self.hull.tracked_vel

    def centres_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        return None  # scored by signed distance to the shapes

    def people_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        return None  # no first-step safety filter

    def past_hulls(self, pasts_m: np.ndarray, groups: np.ndarray) -> np.ndarray:
        """(n, H, 2) entity pasts -> (g, H, 64, 2) the hulls of ``groups`` (g,) at every past
        step (only their members' eggs are built).

        A group of more than ``MAX_MEMBERS`` entities (scan points: a person is dozens) is
        represented by its members whose position now is extreme in one of 64 directions (its
        outline; a group moves nearly rigidly over the 0.7 s of history).
        """
        labels = self.hull.labels
        pos = self.hull.pos_m
        members: list[np.ndarray] = []
        for g in groups:
            m = np.flatnonzero(labels == g)
            if m.size > MAX_MEMBERS:
                extreme = np.argmax(pos[m] @ _DIRECTIONS, axis=0)  # (64,)
                m = m[np.unique(extreme)]
            members.append(m)
        width = max(m.size for m in members)
        # members in slots (g, width); a short group repeats its first member
        slots = np.stack([np.r_[m, np.repeat(m[:1], width - m.size)] for m in members])
        used, local = np.unique(slots, return_inverse=True)
        p = pasts_m[used]
        if self.from_flow:
            v = np.broadcast_to(self.hull.tracked_vel[used][:, None], p.shape)
        else:
            v = history_velocities(p, self.dt_s)
        eggs = self.egg.boundary(p, v)  # (u, H, P, 2)
        return group_support_hulls(eggs, local.reshape(slots.shape))

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        """(n, 8, 2) the entities' pasts (from :class:`MemberPasts`) -> (K, G, V, 2) shapes."""
        pasts = np.asarray(future_m, dtype=float)
        if pasts.ndim != 3 or pasts.shape[1] != self.predictor.history_steps:
            raise ConfigError(f"hull-conv needs (n, {self.predictor.history_steps}, 2) pasts "
                              f"from the member-pasts predictor, got {pasts.shape}")
        if self.from_flow:
            pasts = flow_pasts(self.hull.pos_m[self.hull.tracked], self.hull.tracked_vel,
                               pasts.shape[1], self.dt_s)
        K = self.predictor.horizon
        now = self.hull.hulls_m  # (G, V, 2)
        G = now.shape[0]
        linear = shift_shapes(now, self.group_vel_mps, dt_s=self.dt_s, horizon=K)  # (K,G,V,2)
        if G == 0:
            return linear
        labels = self.hull.labels
        counts = np.bincount(labels, minlength=G)[:, None]
        centres = np.zeros((G, 2))
        np.add.at(centres, labels, self.hull.pos_m)
        centres /= counts
        # groups that stay on the image over the horizon (judged on the hull now): only those
        # are rasterised and forecast
        fit = fits_grid(now - centres[:, None], np.hypot(*self.group_vel_mps.T),
                        self.predictor.grid, horizon_s=K * self.dt_s)
        use = np.zeros((G, K), dtype=bool)
        conv = np.zeros((K, G, 3, 2))
        if fit.any():
            past = self.past_hulls(pasts, np.flatnonzero(fit))
            polys, ok = self.predictor.forecast(past, centres[fit])  # (K, Gf, Vc, 2)
            conv = np.zeros((K, G, polys.shape[2], 2))
            conv[:, fit] = polys
            use[fit] = ok
        V = max(linear.shape[2], conv.shape[2])
        out = np.where(use.T[:, :, None, None], _pad_to(conv, V), _pad_to(linear, V))
        self.fallback_[0] += int((~use).sum())
        self.fallback_[1] += use.size
        return out


class ConvHullRepresentation:
    """``hull-conv``: the convex hull of each group's eggs, forecast by ``predictor``."""

    def __init__(self, egg: EggSpec, predictor: GroupConvPredictor, dt_s: float) -> None:
        self.egg = egg
        self.predictor = predictor
        self.dt_s = dt_s
        self._hull = HullRepresentation(egg)
        self.fallback_ = np.zeros(2, np.int64)  # [linear group-steps, all group-steps]

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray
              ) -> ConvHullLayout:
        hull = self._hull.build(entities, labels, robot_xy)
        G = hull.hulls_m.shape[0]
        group_vel = group_mean_velocity(entities.vel_mps, labels, G)
        return ConvHullLayout(hull, self.egg, self.predictor, self.dt_s, group_vel,
                              from_flow=entities.is_scan, fallback_=self.fallback_)


class MemberPastsStage:
    """The tracked entities' 8-step pasts (the input group-conv's layout rasterises)."""

    history_steps = HISTORY

    def reset(self) -> None:
        pass

    def predict(self, pos_m: np.ndarray, vel_mps: np.ndarray, history_m: np.ndarray | None,
                dt_s: float) -> np.ndarray:
        """(T, 2) positions now, (T, 2) velocities, (T, H, 2) pasts -> (T, 8, 2) pasts (m)."""
        from planners.sgan.predictor import fill_leading

        if pos_m.shape[0] == 0:
            return np.zeros((0, HISTORY, 2))
        if history_m is None:
            raise ConfigError("member-pasts needs the tracked entities' history")
        h = np.asarray(history_m, dtype=float)[:, -HISTORY:]
        if h.shape[1] < HISTORY:
            h = np.concatenate([np.full((h.shape[0], HISTORY - h.shape[1], 2), np.nan), h], 1)
        h[:, -1] = pos_m
        return fill_leading(h, pad="cv")


@dataclass(frozen=True)
class MemberPasts:
    """Predictor factory of group-conv: the entities' pasts (see :class:`MemberPastsStage`)."""

    name: ClassVar[str] = "member-pasts"

    def __call__(self, ctx: StageContext) -> PredictionStage:
        return MemberPastsStage()


@dataclass(frozen=True)
class ConvHulls:
    """Representation factory of group-conv: hulls now, the held-out model of the trial's
    scene for the future (``options`` go to
    :func:`~planners.groupconv.predictor.make_group_conv_predictor`: ``directory``,
    ``threshold``, ``num_threads``)."""

    name: ClassVar[str] = "hull-conv"
    options: tuple[tuple[str, Any], ...] = ()

    def __call__(self, ctx: StageContext) -> RepresentationStage:
        from .predictor import make_group_conv_predictor

        predictor = make_group_conv_predictor(ctx.scene, **dict(self.options))
        return ConvHullRepresentation(ctx.egg(), predictor, ctx.dt_s)

