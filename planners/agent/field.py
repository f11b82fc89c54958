"""The paper's field space (REFERENCE §5) and the study's Cross / Flow layouts.

World frame: metres, x along the robot's way (start (1.0, 4.5) heading +x, goal (9.0, 4.5)),
y to the robot's left; the space is x in [0, 10], y in [0, 9]. "Left" and "right" in the
position names are as seen from the robot at its start.

Each scenario has three starting positions, named and ordered as in
``studyapp.schedule.SCENARIO_POSITIONS``; a trial's ``start_positions[g]`` is the position of
group ``g``. A group is two people walking side by side (``member_gap_m`` apart, across their
walking direction) from the position's centre towards its walking goal (outside the space:
they leave it) at the position's pace.

Cross: two groups cross the robot's way from its left (one ahead, one nearer the start), one
from its right; all three reach the robot's line y = 4.5 about 4 s after the start, when the
robot (0.8 m/s) is near x = 4. Flow: one group walks ahead of the robot, away from it, slower
than the robot (0.6 m/s); two groups come towards it on either side of its line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from planners.errors import ConfigError

__all__ = ["FIELD", "FieldLayout", "GroupStart"]


@dataclass(frozen=True)
class GroupStart:
    """One starting position of a scenario.

    Attributes
    ----------
    name : the run sheet's name (``studyapp.schedule.SCENARIO_POSITIONS``).
    centre_m : (x, y) centre of the pair at the start.
    goal_m : (x, y) where the pair's centre walks to.
    speed_mps : walking pace.
    """

    name: str
    centre_m: tuple[float, float]
    goal_m: tuple[float, float]
    speed_mps: float

    def members(self, gap_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(2, 2) start positions and (2, 2) goals of the two members, side by side.

        The members stand ``gap_m`` apart across the walking direction, member 0 on its left.
        """
        c = np.asarray(self.centre_m, float)
        g = np.asarray(self.goal_m, float)
        d = g - c
        d = d / float(np.hypot(*d))
        left = np.array([-d[1], d[0]]) * (gap_m / 2.0)
        offsets = np.stack([left, -left])
        return c + offsets, g + offsets


_CROSS = (
    GroupStart("left, front", (6.0, 8.5), (6.0, -1.0), 1.0),
    GroupStart("left, back", (3.5, 8.5), (3.5, -1.0), 1.0),
    GroupStart("right", (5.0, 0.5), (5.0, 10.0), 1.0),
)
_FLOW = (
    GroupStart("ahead (walking away)", (3.0, 4.5), (11.0, 4.5), 0.6),
    GroupStart("oncoming, left", (9.5, 5.8), (-1.0, 5.8), 1.0),
    GroupStart("oncoming, right", (9.5, 3.2), (-1.0, 3.2), 1.0),
)


@dataclass(frozen=True)
class FieldLayout:
    """The field space, the robot's start and goal, and the scenarios' starting positions.

    Attributes
    ----------
    width_m, depth_m : the space is x in [0, width_m], y in [0, depth_m] (10 m x 9 m).
    robot_start : (x, y, heading_rad) default robot start.
    goal_m : (x, y) default goal.
    member_gap_m : distance between the two members of a group.
    scenarios : scenario name -> its starting positions, in ``SCENARIO_POSITIONS`` order.
    """

    width_m: float = 10.0
    depth_m: float = 9.0
    robot_start: tuple[float, float, float] = (1.0, 4.5, 0.0)
    goal_m: tuple[float, float] = (9.0, 4.5)
    member_gap_m: float = 0.8
    scenarios: Mapping[str, tuple[GroupStart, ...]] = field(
        default_factory=lambda: MappingProxyType({"cross": _CROSS, "flow": _FLOW})
    )

    def __post_init__(self) -> None:
        if not (self.width_m > 0 and self.depth_m > 0 and self.member_gap_m >= 0):
            raise ConfigError("FieldLayout needs a positive size and a non-negative member gap")
        for name, starts in self.scenarios.items():
            for s in starts:
                if not self.contains(s.centre_m) or not s.speed_mps > 0:
                    raise ConfigError(f"{name}: position {s.name!r} must start inside the space")

    def contains(self, xy: Sequence[float]) -> bool:
        """Whether the point (x, y) lies in the space (edges included)."""
        x, y = float(xy[0]), float(xy[1])
        ok = math.isfinite(x) and math.isfinite(y)
        return ok and 0.0 <= x <= self.width_m and 0.0 <= y <= self.depth_m

    def position_names(self, scenario: str) -> tuple[str, ...]:
        """The names of ``scenario``'s starting positions, by index."""
        return tuple(s.name for s in self.starts(scenario))

    def starts(self, scenario: str) -> tuple[GroupStart, ...]:
        """The starting positions of ``scenario``; ConfigError naming the known ones."""
        try:
            return self.scenarios[scenario]
        except KeyError:
            known = ", ".join(self.scenarios)
            raise ConfigError(f"unknown scenario {scenario!r}; known: {known}") from None

    def check_start_positions(self, scenario: str, start_positions: Sequence[int]) -> None:
        """ConfigError unless ``start_positions`` is a permutation of the scenario's indices."""
        n = len(self.starts(scenario))
        if sorted(int(p) for p in start_positions) != list(range(n)):
            raise ConfigError(
                f"start_positions must be a permutation of 0..{n - 1} (one position per group "
                f"of {scenario!r}), got {list(start_positions)}"
            )

    def groups(
        self, scenario: str, start_positions: Sequence[int]
    ) -> list[tuple[GroupStart, np.ndarray, np.ndarray]]:
        """Per group ``g``: its position, (2, 2) member starts and (2, 2) member goals."""
        self.check_start_positions(scenario, start_positions)
        starts = self.starts(scenario)
        out = []
        for p in start_positions:
            s = starts[int(p)]
            out.append((s, *s.members(self.member_gap_m)))
        return out


FIELD = FieldLayout()
"""The paper's field space and layouts (read-only)."""
