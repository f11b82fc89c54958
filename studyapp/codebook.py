"""The codebook's entry (:class:`Column`) and the export formats, shared by the exports
(:mod:`studyapp.exports`: the ratings, trials, attempts and participants tables) and the robot
trial logs (:mod:`studyapp.services.telemetry`: ``robot_samples``, ``robot_events``) without
either importing the other."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Format = Literal["csv", "parquet"]
FORMATS: tuple[Format, ...] = ("csv", "parquet")


@dataclass(frozen=True)
class Column:
    """One codebook entry."""

    name: str
    type: Literal["int", "str", "datetime", "float"]
    description: str
    unit: str = ""
    allowed: str = ""
    nullable: bool = False
