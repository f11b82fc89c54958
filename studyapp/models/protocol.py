"""A study's protocol: rating items, demographic questions, the design."""

from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    field_validator,
    model_validator,
)
from sqlmodel import Field

from studyapp.models.common import (
    AGE_BANDS,
    MAX_CONDITIONS,
    MAX_SCENARIOS,
    MAX_TRIALS_PER_SESSION,
    SCALE_MAX,
    SCALE_MIN,
    ItemKey,
)


# --------------------------------------------------------------------------- protocol
class RatingItem(BaseModel):
    """One rating item on the 1-7 scale, e.g. ``naturalness``.

    ``anchors`` labels scale points (keys 1..7; 1 and 7 are required, the others optional).
    """

    model_config = ConfigDict(frozen=True)

    key: ItemKey
    prompt: str
    anchors: dict[int, str]


    @field_validator("anchors")
    @classmethod
    def _anchors(cls, v: dict[int, str]) -> dict[int, str]:
        bad = [k for k in v if not SCALE_MIN <= k <= SCALE_MAX]
        if bad:
            raise ValueError(f"anchor keys must be in {SCALE_MIN}..{SCALE_MAX}, got {bad}")
        if SCALE_MIN not in v or SCALE_MAX not in v:
            raise ValueError(f"anchors need labels for {SCALE_MIN} and {SCALE_MAX}")
        return dict(sorted(v.items()))


class DemographicItem(BaseModel):
    """One demographic question asked at registration: a choice among ``choices``.

    ``key`` is the export column (``age_band``); ``choices`` the allowed answers in display
    order (the answer is optional: a participant may leave it blank).
    """

    model_config = ConfigDict(frozen=True)

    key: ItemKey
    label: str = Field(min_length=1, max_length=200)
    choices: list[str] = Field(min_length=1, max_length=32)


    @field_validator("choices")
    @classmethod
    def _choices(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v) or any(not c.strip() or len(c) > 64 for c in v):
            raise ValueError("choices must be unique, non-empty, at most 64 characters")
        return v


#: what registration asks by default: the age band and familiarity with robots (1-7)
DEFAULT_DEMOGRAPHICS: tuple[DemographicItem, ...] = (
    DemographicItem(key="age_band", label="Age band", choices=list(AGE_BANDS)),
    DemographicItem(key="robot_familiarity",
                    label="Familiarity with robots (1 none - 7 daily work)",
                    choices=[str(i) for i in range(SCALE_MIN, SCALE_MAX + 1)]),
)


class StudyProtocol(BaseModel):
    """The design of a study (stored as JSON on :class:`Study`).

    ``conditions`` are planner names (``edge-mpc``, ``crowdattn-rl``); a block is one
    (scenario, condition) pair with ``trials_per_block`` trials; participants come in
    ``n_groups`` groups of ``group_size``; ``counterbalancing`` picks the block order scheme
    (``paper``: scenario order and per-scenario planner order rotated; ``williams``: a Williams
    Latin square over all blocks), see :mod:`studyapp.schedule`. ``sessions_planned`` is how
    many sessions the study means to run: the design is checked for balance over that many
    (:func:`studyapp.services.design.planned_balance`); the default ``flip``
    (``within_session``) is balanced for any number of sessions, one included.
    ``demographics`` are the questions asked at registration (exported per participant).

    Sizes are bounded: at most :data:`MAX_CONDITIONS` planners, :data:`MAX_SCENARIOS`
    scenarios and :data:`MAX_TRIALS_PER_SESSION` trials per session
    (planners x scenarios x trials_per_block).
    """

    model_config = ConfigDict(frozen=True)

    conditions: list[str] = Field(min_length=1, max_length=MAX_CONDITIONS)
    scenarios: list[str] = Field(min_length=1, max_length=MAX_SCENARIOS)
    trials_per_block: int = Field(ge=1, le=100)
    n_groups: int = Field(ge=1, le=26)
    group_size: int = Field(ge=1, le=50)
    rating_items: list[RatingItem] = Field(min_length=1)
    counterbalancing: Literal["paper", "williams"] = "paper"
    flip: Literal["between_sessions", "within_session"] = "within_session"
    seed: int = 0
    sessions_planned: int = Field(default=1, ge=1, le=1000)
    demographics: list[DemographicItem] = Field(
        default_factory=lambda: list(DEFAULT_DEMOGRAPHICS), max_length=16)

    @model_validator(mode="after")
    def _unique(self) -> "StudyProtocol":
        for name in ("conditions", "scenarios"):
            vals = getattr(self, name)
            if len(set(vals)) != len(vals) or any(not v.strip() for v in vals):
                raise ValueError(f"{name} must be unique, non-empty names")
        keys = [i.key for i in self.rating_items]
        if len(set(keys)) != len(keys):
            raise ValueError("rating item keys must be unique")
        dkeys = [d.key for d in self.demographics]
        if len(set(dkeys)) != len(dkeys):
            raise ValueError("demographic keys must be unique")
        n_trials = len(self.conditions) * len(self.scenarios) * self.trials_per_block
        if n_trials > MAX_TRIALS_PER_SESSION:
            raise ValueError(
                f"trials_per_block: planners x scenarios x trials_per_block = {n_trials} trials "
                f"per session, at most {MAX_TRIALS_PER_SESSION}")
        return self

    @property
    def item_keys(self) -> list[str]:
        return [i.key for i in self.rating_items]

    @property
    def n_participants(self) -> int:
        return self.n_groups * self.group_size


def paper_protocol(seed: int = 0) -> StudyProtocol:
    """The paper's field study (REFERENCE.md section 5): 6 participants in 3 groups of 2,
    Cross and Flow, edge-mpc vs crowdattn-rl, 3 trials per block, naturalness and comfort 1-7."""
    return StudyProtocol(
        conditions=["edge-mpc", "crowdattn-rl"],
        scenarios=["cross", "flow"],
        trials_per_block=3,
        n_groups=3,
        group_size=2,
        rating_items=[
            RatingItem(
                key="naturalness",
                prompt="How natural was the robot's motion?",
                anchors={1: "very unnatural", 4: "neutral", 7: "very natural"},
            ),
            RatingItem(
                key="comfort",
                prompt="How comfortable did you feel near the robot?",
                anchors={1: "very uncomfortable", 4: "neutral", 7: "very comfortable"},
            ),
        ],
        counterbalancing="paper",
        seed=seed,
    )
