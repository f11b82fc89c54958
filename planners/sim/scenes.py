"""Benchmark scenes: test region, start/goal pairs and raw-file facts (REFERENCE.md §2).

``SCENE_SPECS`` maps a scene name to a frozen :class:`SceneSpec`. Coordinates are metres in
the world frame of the raw annotations. The first start/goal pair runs with the dominant
pedestrian flow (Flow task), the second across it (Cross task); both are used in both
directions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from planners.errors import ConfigError

Point = tuple[float, float]
Pair = tuple[Point, Point]
SceneKind = Literal["eth", "ucy", "synthetic"]


@dataclass(frozen=True)
class SceneSpec:
    """One benchmark scene.

    Attributes
    ----------
    name : scene name (``eth``, ``hotel``, ``zara1``, ``zara2``, ``univ``, ``synthetic``).
    region_m : test region ``((xmin, ymin), (xmax, ymax))``; a trial needs >= 5 people in it.
    flow_pair : ``(start, goal)`` of the Flow task (also run reversed).
    cross_pair : ``(start, goal)`` of the Cross task (also run reversed).
    raw_path : annotation file relative to the dataset root (``""`` for synthetic scenes).
    kind : ``eth`` (``obsmat.txt``), ``ucy`` (``.vsp`` splines) or ``synthetic``.
    video_fps : true frame rate of the video the annotation frame numbers count.
    reference_fps : frame rate the reference (G-MPC / edge-MPC) loader assumes; differs from
        ``video_fps`` only for HOTEL (15 instead of 25).
    """

    name: str
    region_m: tuple[Point, Point]
    flow_pair: Pair
    cross_pair: Pair
    raw_path: str
    kind: SceneKind
    video_fps: float
    reference_fps: float

    def __post_init__(self) -> None:
        (xmin, ymin), (xmax, ymax) = self.region_m
        if not (xmin < xmax and ymin < ymax):
            raise ConfigError(f"scene {self.name!r}: empty region {self.region_m}")
        if self.video_fps <= 0 or self.reference_fps <= 0:
            raise ConfigError(f"scene {self.name!r}: frame rates must be positive")
        if self.kind not in ("eth", "ucy", "synthetic"):
            raise ConfigError(f"scene {self.name!r}: unknown kind {self.kind!r}")

    @property
    def region_centre_m(self) -> Point:
        """Centre of the test region."""
        (xmin, ymin), (xmax, ymax) = self.region_m
        return ((xmin + xmax) / 2.0, (ymin + ymax) / 2.0)

    @property
    def pairs(self) -> Mapping[str, Pair]:
        """``{"flow": flow_pair, "cross": cross_pair}``."""
        return {"flow": self.flow_pair, "cross": self.cross_pair}


_ETH = "raw/ewap_dataset"
_UCY = "raw/ucy_dataset"

_SPECS: dict[str, SceneSpec] = {
    "eth": SceneSpec(
        name="eth",
        region_m=((2.0, 2.0), (8.0, 8.0)),
        flow_pair=((-8.0, 5.0), (15.0, 5.0)),
        cross_pair=((5.0, 0.0), (5.0, 12.5)),
        raw_path=f"{_ETH}/seq_eth/obsmat.txt",
        kind="eth",
        video_fps=15.0,
        reference_fps=15.0,
    ),
    "hotel": SceneSpec(
        name="hotel",
        region_m=((-1.0, -6.0), (5.0, 0.0)),
        flow_pair=((2.0, -10.5), (2.0, 4.5)),
        cross_pair=((5.0, -3.0), (-3.0, -3.0)),
        raw_path=f"{_ETH}/seq_hotel/obsmat.txt",
        kind="eth",
        video_fps=25.0,
        reference_fps=15.0,
    ),
    "zara1": SceneSpec(
        name="zara1",
        region_m=((4.5, 2.0), (10.5, 8.0)),
        flow_pair=((-0.5, 5.0), (15.5, 5.0)),
        cross_pair=((7.5, 8.0), (7.5, 2.0)),
        raw_path=f"{_UCY}/zara/data_zara/crowds_zara01.vsp",
        kind="ucy",
        video_fps=25.0,
        reference_fps=25.0,
    ),
    "zara2": SceneSpec(
        name="zara2",
        region_m=((4.5, 3.0), (10.5, 9.0)),
        flow_pair=((-0.5, 6.0), (16.0, 6.0)),
        cross_pair=((7.5, 9.0), (7.5, 2.5)),
        raw_path=f"{_UCY}/zara/data_zara/crowds_zara02.vsp",
        kind="ucy",
        video_fps=25.0,
        reference_fps=25.0,
    ),
    "univ": SceneSpec(
        name="univ",
        region_m=((4.5, 3.0), (10.5, 9.0)),
        flow_pair=((0.0, 6.0), (16.0, 6.0)),
        cross_pair=((7.5, 13.0), (7.5, 0.0)),
        raw_path=f"{_UCY}/university_students/data_university_students/students003.vsp",
        kind="ucy",
        video_fps=25.0,
        reference_fps=25.0,
    ),
    "synthetic": SceneSpec(
        name="synthetic",
        region_m=((-3.0, -3.0), (3.0, 3.0)),
        flow_pair=((-10.0, 0.0), (10.0, 0.0)),
        cross_pair=((0.0, -10.0), (0.0, 10.0)),
        raw_path="",
        kind="synthetic",
        video_fps=10.0,
        reference_fps=10.0,
    ),
}

SCENE_SPECS: Mapping[str, SceneSpec] = MappingProxyType(_SPECS)


def scene_spec(name: str) -> SceneSpec:
    """The spec of scene ``name``; raises :class:`ConfigError` listing the known scenes."""
    try:
        return SCENE_SPECS[name]
    except KeyError:
        known = ", ".join(SCENE_SPECS)
        raise ConfigError(f"unknown scene {name!r}; known scenes: {known}") from None
