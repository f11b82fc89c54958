"""Speed of the LiDAR perception stage: scan -> entities -> groups -> pentagons per control
step on a synthetic crowd (a benchmark, not a test; ``crowdnav speed`` prints it).

The stage itself is :class:`planners.perception.ScanPerception`,
:func:`planners.grouping.group_labels` and
:func:`planners.representations.visible_edge_pentagons`.
"""

from __future__ import annotations

import time

import numpy as np

from planners.grouping import GroupingParams, group_labels
from planners.perception import ScanPerception, VelocityMode
from planners.representations import visible_edge_pentagons
from planners.sim.lidar import simulate_scan
from planners.types import Observation


def _crowd(rng: np.random.Generator, n_peds: int) -> tuple[np.ndarray, np.ndarray]:
    """``n_peds`` pedestrians in groups of 1-3 around the origin, 2-10 m away."""
    pos: list[np.ndarray] = []
    vel: list[np.ndarray] = []
    while len(pos) < n_peds:
        size = int(rng.integers(1, 4))
        r, phi = rng.uniform(2.5, 10.0), rng.uniform(-np.pi, np.pi)
        centre = r * np.array([np.cos(phi), np.sin(phi)])
        heading = rng.uniform(-np.pi, np.pi)
        v = rng.uniform(0.0, 1.6) * np.array([np.cos(heading), np.sin(heading)])
        side = np.array([-np.sin(heading), np.cos(heading)])
        for k in range(min(size, n_peds - len(pos))):
            pos.append(centre + (k - (size - 1) / 2) * 1.1 * side)
            vel.append(v + rng.normal(0.0, 0.05, 2))
    return np.array(pos), np.array(vel)


def scan_to_pentagons(
    n_peds: int = 30,
    n_steps: int = 200,
    *,
    velocity_mode: VelocityMode = "tracking",
    scene: str = "eth",
    seed: int = 0,
) -> dict[str, float]:
    """Time scan -> entities -> groups -> pentagons per step on a synthetic crowd.

    ``n_peds`` pedestrians walk at constant velocity around a robot at the origin; every step
    (0.1 s) a 1,440-ray scan is taken (:func:`planners.sim.lidar.simulate_scan`, outside the
    timing) and the stage runs on it:
    :class:`ScanPerception`, :func:`~planners.grouping.group_labels` with the scene's LiDAR
    parameters, :func:`~planners.representations.visible_edge_pentagons` (egg offset 0.5 m).

    Returns
    -------
    dict with ``median_s``, ``p90_s`` and ``min_s`` (wall seconds per step), ``cpu_median_s``
    (process CPU seconds per step: less sensitive to other processes sharing the cores),
    ``hz`` (1 / median wall), and the mean ``points`` (kept scan points) and ``groups``.
    """
    rng = np.random.default_rng(seed)
    pos, vel = _crowd(rng, n_peds)
    robot = np.zeros(2)
    dt = 0.1
    params = GroupingParams.for_scene(scene, lidar=True)
    size_const = 0.25 if scene.lower() == "univ" else 0.35
    perception = ScanPerception(velocity_mode=velocity_mode)
    times, cpu_times, points, groups = [], [], [], []
    for step in range(n_steps + 1):
        scan, hit = simulate_scan(robot, pos + step * dt * vel, rng=rng)
        scan_vel = vel[hit]
        obs = Observation(
            t_s=step * dt,
            dt_s=dt,
            robot_pos_m=robot,
            robot_vel_mps=np.zeros(2),
            robot_heading_rad=0.0,
            goal_m=np.array([10.0, 0.0]),
            scan_m=scan,
            scan_vel_mps=scan_vel,
            scene=scene,
        )
        t0, c0 = time.perf_counter(), time.process_time()
        ent = perception.fit_predict(obs)
        labels = group_labels(ent.pos_m, ent.vel_mps, params)
        pent, _ = visible_edge_pentagons(
            robot, ent.pos_m, ent.vel_mps, labels, size_const=size_const, egg_offset_m=0.5
        )
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        if step > 0:  # the first step only warms up
            times.append(elapsed)
            cpu_times.append(cpu)
            points.append(ent.n)
            groups.append(pent.shape[0])
    median = float(np.median(times))
    return {
        "median_s": median,
        "p90_s": float(np.percentile(times, 90)),
        "min_s": float(np.min(times)),
        "cpu_median_s": float(np.median(cpu_times)),
        "hz": 1.0 / median,
        "points": float(np.mean(points)),
        "groups": float(np.mean(groups)),
    }
