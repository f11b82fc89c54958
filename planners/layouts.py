"""Representations: entities + group labels -> shapes now, and the shapes of every future step.

A representation stage's ``build(entities, labels, robot_xy)`` returns a layout; the layout
says which entities must be forecast (``tracked``, with the velocity ``tracked_vel`` a
constant-velocity forecast extrapolates) and turns their (T, K, 2) forecasts into (K, S, V, 2)
shapes with ``at_steps``.

* ``ped`` (:class:`EggRepresentation`): every entity is its egg (``n_points`` boundary points);
  each egg moves rigidly with its entity's forecast (its shape and heading stay the current
  ones). By default (the paper's rule) the layout also gives the entities' forecast centres,
  and the MPC scores the distance to the nearest centre with the eggs as a hit test
  (``centres_at_steps``): by default the paper's code's test, the nearest entity's analytic
  egg (:class:`planners.mpc.EggCentres`); ``hit_test="any-polygon"`` keeps our earlier test
  (inside any of the egg polygons). ``centre_distance=False`` (``ped-boundary``) scores the
  signed distance to the egg boundaries.
* ``hull`` (:class:`HullRepresentation`): a group is the convex hull of its members' eggs
  (G-MPC). When every member of a group has the same forecast displacement (no prediction;
  the group's mean velocity, the paper's "shift by the group's mean velocity") the hull moves
  rigidly; otherwise (Social-GAN per member) the hull of the moved eggs is rebuilt per step.
* ``edge`` (:class:`EdgeRepresentation`): the visible-edge pentagon (edge-MPC). The three key
  members (left, closest, right, :func:`planners.representations.group_keypoints`) are chosen
  now and keep their roles; their forecasts are turned back into a pentagon at every step,
  seen from the robot's current position, eggs with the members' current velocities.
  Safe by default (``guarded``): the eggs of the key members and of the entities within
  ``guard_m`` of the robot (at most the 3 nearest of each group) join the obstacle set, moved
  by their forecasts (from inside an egg the pentagon is built behind the robot and no longer
  covers the person, REFERENCE §4), and the closest-member role has hysteresis (last step's
  closest member keeps it while it is at most ``hysteresis_m`` further than the closest, so the
  pentagon does not flip between two members every step). ``edge-pure`` (``guarded=False``)
  is the paper's method.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from planners.geometry.egg import egg_boundary
from planners.geometry.hull import group_hull_spaces
from planners.mpc import Centres, EggCentres
from planners.perception import Entities
from planners.predictors import group_mean_velocity
from planners.representations import group_keypoints, pentagons_from_members

__all__ = [
    "EdgeLayout",
    "EdgeRepresentation",
    "EggLayout",
    "EggRepresentation",
    "EggSpec",
    "HullLayout",
    "HullRepresentation",
    "PedHitTest",
]

PedHitTest = Literal["nearest-egg", "any-polygon"]
"""The pedestrian rule's hit test: the nearest entity's analytic egg (the paper's code) or any
egg polygon (ours before)."""


@dataclass(frozen=True)
class EggSpec:
    """Egg model options resolved for one scene and perception.

    ``n_points`` boundary points, ``size_const`` (UNIV 0.25, else 0.35), ``offset_m`` shrink
    (0.5 m for scan points, else 0).
    """

    n_points: int
    size_const: float
    offset_m: float

    def boundary(self, pos_m: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
        """(n, 2) positions (m) and velocities (m/s) -> (n, n_points, 2) egg boundaries (m)."""
        return egg_boundary(pos_m, vel_mps, self.n_points, self.size_const, self.offset_m)


def _is_static(future_m: np.ndarray) -> bool:
    return bool(np.all(future_m == future_m[:, :1]))


@dataclass(frozen=True, eq=False)
class EggLayout:
    """``ped``: one egg per entity, each moved by its entity's forecast displacement."""

    pos_m: np.ndarray  # (n, 2)
    eggs_m: np.ndarray  # (n, V, 2)
    tracked: np.ndarray
    tracked_vel: np.ndarray
    centre_distance: bool = True
    hit_test: PedHitTest = "nearest-egg"
    egg: EggSpec | None = None  # size constant and shrink of the analytic egg

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        disp = np.transpose(future_m - self.pos_m[:, None, :], (1, 0, 2))  # (K, n, 2)
        return self.eggs_m[None] + disp[:, :, None, :]

    def centres_at_steps(self, future_m: np.ndarray) -> Centres | None:
        """The entities' forecast positions (every entity is tracked), or None: with the
        ``nearest-egg`` hit test an :class:`~planners.mpc.EggCentres` (eggs shaped by the
        current velocities, moved with the forecasts), else the (K, n, 2) centres."""
        if not self.centre_distance:
            return None
        centres = np.transpose(future_m, (1, 0, 2))
        if self.hit_test == "any-polygon" or self.egg is None:
            return centres
        return EggCentres(centres, self.tracked_vel, self.egg.size_const, self.egg.offset_m)

    def people_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        return None  # no first-step safety filter


def _pad_vertices(polys: np.ndarray, n_vertices: int) -> np.ndarray:
    """(..., V, 2) -> (..., n_vertices, 2) by repeating the last vertex (a copy)."""
    extra = n_vertices - polys.shape[-2]
    if extra <= 0:
        return polys.copy()
    tail = np.repeat(polys[..., -1:, :], extra, axis=-2)
    return np.concatenate([polys, tail], axis=-2)


@dataclass(frozen=True, eq=False)
class HullLayout:
    """``hull``: convex hull of the members' eggs; rigid when a group moves as one."""

    pos_m: np.ndarray  # (n, 2)
    eggs_m: np.ndarray  # (n, Ve, 2)
    labels: np.ndarray  # (n,)
    hulls_m: np.ndarray  # (G, V, 2) now
    tracked: np.ndarray
    tracked_vel: np.ndarray

    def centres_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        return None  # scored by signed distance to the shapes

    def people_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        return None  # no first-step safety filter

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        disp = future_m - self.pos_m[:, None, :]  # (n, K, 2)
        G = self.hulls_m.shape[0]
        K = disp.shape[1]
        first = np.full(G, -1, dtype=np.int64)
        first[self.labels[::-1]] = np.arange(self.labels.size)[::-1]  # first member per group
        group_disp = disp[first]  # (G, K, 2)
        shifted = self.hulls_m[None] + np.transpose(group_disp, (1, 0, 2))[:, :, None, :]
        # a group whose members all move alike (one member, no prediction, the group's mean
        # velocity) keeps its hull, shifted; only the others are rebuilt at every step
        spread = np.zeros(G)
        np.maximum.at(spread, self.labels, np.abs(disp - group_disp[self.labels]).max(axis=(1, 2)))
        rebuild = np.flatnonzero(spread > 1e-12)
        if rebuild.size == 0:
            return shifted
        moved = self.eggs_m[:, None] + disp[:, :, None, :]  # (n, K, Ve, 2)
        members = [np.flatnonzero(self.labels == g) for g in rebuild]
        new = group_hull_spaces([moved[m, k] for k in range(K) for m in members])
        new = new.reshape(K, rebuild.size, -1, 2)
        V = max(shifted.shape[2], new.shape[2])
        out = _pad_vertices(shifted, V)
        out[:, rebuild] = _pad_vertices(new, V)
        return out


@dataclass(frozen=True, eq=False)
class EdgeLayout:
    """``edge``: three key members per group, turned into a pentagon per forecast step, and
    the eggs of the guarded entities (none for ``edge-pure``) after the pentagons."""

    robot_xy: np.ndarray
    keys: np.ndarray  # (G, 3) indices into the entities
    key_vel: np.ndarray  # (G, 3, 2)
    tracked: np.ndarray  # unique key and guarded indices
    tracked_vel: np.ndarray
    inverse: np.ndarray  # (G * 3,) position of each key in ``tracked``
    egg: EggSpec
    offset_m: float
    guard_inverse: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (E,)
    guard_pos_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (E, 2)
    guard_eggs_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))  # (E, V, 2)
    guarded: bool = False
    scan_filter: bool = False

    def centres_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        return None  # scored by signed distance to the shapes

    def people_at_steps(self, future_m: np.ndarray) -> np.ndarray | None:
        """(K, E, 2) forecast positions of the guarded entities (the first-step safety filter
        of :meth:`planners.mpc.SamplingMpc.command`); None for ``edge-pure``.

        Scan points lie on the near side of a person, the egg offset (0.5 m) short of the
        centre the clearance is measured to: without ``scan_filter`` they are not filtered
        (the default, as benchmarked); with it each is moved that far away from the robot along
        its ray, where the person's centre is."""
        if not self.guarded or (self.egg.offset_m > 0 and not self.scan_filter):
            return None
        fut = np.transpose(future_m[self.guard_inverse], (1, 0, 2))  # (K, E, 2)
        if self.egg.offset_m > 0:
            ray = self.guard_pos_m - self.robot_xy  # (E, 2)
            norm = np.hypot(ray[:, 0], ray[:, 1])[:, None]
            fut = fut + self.egg.offset_m * ray / np.maximum(norm, 1e-9)
        return fut

    def at_steps(self, future_m: np.ndarray) -> np.ndarray:
        G = self.keys.shape[0]
        K = future_m.shape[1]
        if G == 0:
            return np.zeros((K, 0, 5, 2))
        static = _is_static(future_m)
        fut = future_m[:, :1] if static else future_m
        key_xy = fut[self.inverse].reshape(G, 3, fut.shape[1], 2).transpose(2, 0, 1, 3)
        pent = pentagons_from_members(
            self.robot_xy,
            key_xy,
            self.key_vel[None],
            self.offset_m,
            size_const=self.egg.size_const,
            egg_offset_m=self.egg.offset_m,
            n_points=self.egg.n_points,
        )
        pent = np.broadcast_to(pent, (K, G, 5, 2)) if static else pent
        E = self.guard_inverse.size
        if E == 0:
            return pent
        disp = np.transpose(future_m[self.guard_inverse] - self.guard_pos_m[:, None, :], (1, 0, 2))
        eggs = self.guard_eggs_m[None] + disp[:, :, None, :]  # (K, E, V, 2)
        V = max(5, eggs.shape[2])
        return np.concatenate([_pad_vertices(pent, V), _pad_vertices(eggs, V)], axis=1)


class EggRepresentation:
    """``ped``: one egg per entity (no grouping needed); ``centre_distance`` as in
    :class:`EggLayout`."""

    def __init__(
        self, egg: EggSpec, *, centre_distance: bool = True, hit_test: PedHitTest = "nearest-egg"
    ) -> None:
        if hit_test not in ("nearest-egg", "any-polygon"):
            raise ValueError(f"hit_test must be nearest-egg or any-polygon, not {hit_test!r}")
        self.egg = egg
        self.centre_distance = centre_distance
        self.hit_test: PedHitTest = hit_test

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> EggLayout:
        pos, vel = entities.pos_m, entities.vel_mps
        return EggLayout(pos, self.egg.boundary(pos, vel), np.arange(entities.n), vel,
                         self.centre_distance, self.hit_test, self.egg)


class HullRepresentation:
    """``hull``: the convex hull of each group's eggs."""

    def __init__(self, egg: EggSpec) -> None:
        self.egg = egg

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> HullLayout:
        pos, vel = entities.pos_m, entities.vel_mps
        eggs = self.egg.boundary(pos, vel)
        G = int(labels.max()) + 1 if labels.size else 0
        hulls = group_hull_spaces([eggs[labels == g] for g in range(G)])  # (G, V, 2)
        mean_vel = group_mean_velocity(vel, labels, G)[labels] if G else vel
        return HullLayout(pos, eggs, labels, hulls, np.arange(entities.n), mean_vel)


class EdgeRepresentation:
    """``edge``: each group's visible-edge pentagon, ``offset_m`` deep.

    Parameters
    ----------
    egg, offset_m : the egg model and the pentagon depth (1.0 m).
    guarded : add the eggs of the key members and of the entities within ``guard_m`` of the
        robot to the obstacle set, and keep last step's closest member within
        ``hysteresis_m`` (the safe default); False: the paper's pure method.
    guard_m : radius around the robot whose entities' eggs join (m).
    guard_per_group : at most this many of them per group, the nearest (3).
    hysteresis_m : margin of the closest-member hysteresis (m).
    dt_s : planner step, to carry last step's closest members forward (s).
    match_m : a member within this of where last step's closest member is expected now is
        that member (m; pedestrians and scan points alike, no ids needed).
    guard_egg : the egg model of the guarded entities' eggs (None: ``egg``).
    scan_filter : scan points too go through the first-step safety filter, at the person's
        centre behind them (:meth:`EdgeLayout.people_at_steps`).
    """

    def __init__(
        self,
        egg: EggSpec,
        offset_m: float,
        *,
        guarded: bool = True,
        guard_m: float = 1.5,
        guard_per_group: int = 3,
        hysteresis_m: float = 0.3,
        dt_s: float = 0.1,
        match_m: float = 0.3,
        guard_egg: EggSpec | None = None,
        scan_filter: bool = False,
    ) -> None:
        self.egg = egg
        self.guard_egg = egg if guard_egg is None else guard_egg
        self.scan_filter = scan_filter
        self.offset_m = offset_m
        self.guarded = guarded
        self.guard_m = guard_m
        self.guard_per_group = guard_per_group
        self.hysteresis_m = hysteresis_m
        self.dt_s = dt_s
        self.match_m = match_m
        self._last_closest_m = np.zeros((0, 2))  # where last step's closest members are now

    def _preferred(self, pos: np.ndarray) -> np.ndarray | None:
        last = self._last_closest_m
        if not self.guarded or last.shape[0] == 0 or pos.shape[0] == 0:
            return None
        d2 = np.sum((pos[:, None, :] - last[None, :, :]) ** 2, axis=-1)
        return d2.min(axis=1) <= self.match_m**2

    def _near(self, pos: np.ndarray, labels: np.ndarray, robot: np.ndarray) -> np.ndarray:
        """Entities within ``guard_m`` of the robot, at most ``guard_per_group`` nearest of
        each group (a person seen by the LiDAR is dozens of scan points close together)."""
        d2 = np.sum((pos - robot) ** 2, axis=1)
        near = np.flatnonzero(d2 < self.guard_m**2)
        if near.size == 0:
            return near
        lab = np.asarray(labels, np.int64)[near]
        order = np.lexsort((d2[near], lab))
        first = np.r_[0, np.flatnonzero(np.diff(lab[order])) + 1]
        rank = np.arange(order.size) - np.repeat(first, np.diff(np.r_[first, order.size]))
        return near[order[rank < self.guard_per_group]]

    def build(self, entities: Entities, labels: np.ndarray, robot_xy: np.ndarray) -> EdgeLayout:
        pos, vel = entities.pos_m, entities.vel_mps
        robot = np.asarray(robot_xy, float)
        keys = group_keypoints(robot, pos, labels, prefer=self._preferred(pos),
                               margin_m=self.hysteresis_m)  # (G, 3)
        if not self.guarded:
            tracked, inverse = np.unique(keys.ravel(), return_inverse=True)
            return EdgeLayout(robot, keys, vel[keys], tracked, vel[tracked],
                              inverse.reshape(-1), self.egg, self.offset_m)
        closest = keys[:, 1]
        self._last_closest_m = pos[closest] + vel[closest] * self.dt_s
        guard = np.union1d(keys.ravel(), self._near(pos, labels, robot))
        tracked, inverse = np.unique(np.concatenate([keys.ravel(), guard]), return_inverse=True)
        n_keys = keys.size
        return EdgeLayout(
            robot, keys, vel[keys], tracked, vel[tracked], inverse[:n_keys], self.egg,
            self.offset_m, inverse[n_keys:], pos[guard],
            self.guard_egg.boundary(pos[guard], vel[guard]), guarded=True,
            scan_filter=self.scan_filter,
        )
